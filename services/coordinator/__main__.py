"""``python -m edgetrace.services.coordinator``: the coordinator service (liveliness "coordinator")."""

from edgetrace.services.coordinator.service import setup
from edgetrace.shared.service import run_service

if __name__ == "__main__":
    run_service("coordinator", setup)
