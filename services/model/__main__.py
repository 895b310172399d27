"""``python -m services.model``: the model server (liveliness name "model")."""

from services.model.server import setup
from shared.service import run_service

if __name__ == "__main__":
    run_service("model", setup)
