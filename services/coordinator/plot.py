"""A run drawn in the paper's style: taps as red crosses, moves between them as blue lines, the edge
estimates joined in black, the true outline in grey, the start marked."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.coordinator.scoring import Metrics


def plot_run(record: RunRecord, path: str | Path, *, outline_mm: np.ndarray | None = None,
             title: str | None = None, metrics: Metrics | None = None) -> Path:
    """Save the figure of ``record`` to ``path`` (png or pdf by suffix) and return the path; the title
    says the stimulus, the step, how the run ended and, with ``metrics``, whether it tracked and its error."""
    fig, ax = plt.subplots(figsize=(5.0, 5.0), dpi=120)
    try:
        if outline_mm is not None and len(outline_mm):
            closed = np.vstack([outline_mm, outline_mm[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="0.6", lw=2.5, label="true edge", zorder=1)
        taps = record.tap_points()
        if len(taps):
            ax.plot(taps[:, 0], taps[:, 1], color="tab:blue", lw=0.6, alpha=0.7, label="moves", zorder=2)
            ax.plot(taps[:, 0], taps[:, 1], "x", color="red", ms=3.5, mew=0.8, label="taps", zorder=3)
        edges = record.edge_points()
        if len(edges):
            ax.plot(edges[:, 0], edges[:, 1], "-", color="black", lw=1.2, label="edge estimate", zorder=4)
        ax.plot(*record.start[:2], "o", mfc="none", mec="green", ms=9, mew=1.5, label="start", zorder=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(title or run_title(record, metrics), fontsize=9)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
        ax.grid(alpha=0.2)
        fig.tight_layout()
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out


def display_name(stimulus: str | None) -> str:
    """A stimulus name for people: ``foam_brick`` → ``foam brick``."""
    return (stimulus or "unknown stimulus").replace("_", " ")


def run_title(record: RunRecord, metrics: Metrics | None = None) -> str:
    """``foam brick · step 5.0 mm · completed, tracked · mean error 0.42 mm · 2 lines``: tracked and the
    error only when the run was scored against a truth."""
    step = record.settings.get("step_mm")
    state = "completed" if record.completed else "not completed"
    parts = [display_name(record.stimulus), f"step {step} mm"]
    if metrics is not None and metrics.tracked is not None:
        state += ", tracked" if metrics.tracked else ", not tracked"
    parts.append(state)
    if metrics is not None and metrics.mean_error_mm is not None:
        parts.append(f"mean error {metrics.mean_error_mm:.2f} mm")
    parts.append(f"{record.lines_added} line" + ("" if record.lines_added == 1 else "s"))
    return " · ".join(parts)
