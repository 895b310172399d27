"""``python -m services.pins``: the pin extraction service (liveliness "pins")."""

from services.pins.server import setup
from shared.service import run_service

if __name__ == "__main__":
    run_service("pins", setup)
