"""``python -m sim``: the simulated rig service (liveliness "sim")."""

from shared.service import run_service
from sim.service import setup

if __name__ == "__main__":
    run_service("sim", setup)
