"""``python -m services.arm``: the ABB bridge service (liveliness "arm")."""

from services.arm.bridge import setup
from shared.service import run_service

if __name__ == "__main__":
    run_service("arm", setup)
