"""``python -m services.coordinator``: the coordinator service (liveliness "coordinator")."""

from services.coordinator.service import setup
from shared.service import run_service

if __name__ == "__main__":
    run_service("coordinator", setup)
