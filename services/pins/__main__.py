"""``python -m edgetrace.services.pins``: the pin extraction service (liveliness "pins")."""

from edgetrace.services.pins.server import setup
from edgetrace.shared.service import run_service

if __name__ == "__main__":
    run_service("pins", setup)
