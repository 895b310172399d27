"""``python -m edgetrace.sim``: the simulated rig service (liveliness "sim")."""

from edgetrace.shared.service import run_service
from edgetrace.sim.service import setup

if __name__ == "__main__":
    run_service("sim", setup)
