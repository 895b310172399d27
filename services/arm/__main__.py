"""``python -m edgetrace.services.arm``: the ABB bridge service (liveliness "arm")."""

from edgetrace.services.arm.bridge import setup
from edgetrace.shared.service import run_service

if __name__ == "__main__":
    run_service("arm", setup)
