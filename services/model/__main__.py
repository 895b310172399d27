"""``python -m edgetrace.services.model``: the model server (liveliness name "model")."""

from edgetrace.services.model.server import setup
from edgetrace.shared.service import run_service

if __name__ == "__main__":
    run_service("model", setup)
