"""A run's plot redrawn from its recording alone (the same figure ``edgetrace run`` draws from the run)."""

from __future__ import annotations

from pathlib import Path

from edgetrace.services.coordinator.plot import plot_run
from edgetrace.services.observe.recording import read


def plot_recording(recording: str | Path, path: str | Path) -> Path:
    """Draw the run recorded in ``recording`` (taps, moves, edge estimates, the outline when recorded) to
    ``path`` (png or pdf by suffix); returns the path."""
    rec = read(recording)
    return plot_run(rec.to_record(), path, outline_mm=rec.outline_mm())
