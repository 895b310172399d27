"""``python -m edgetrace.sim.figures [OUT]``: the README figure docs/img/sim-taps.png — the peak frame of an
on-edge and an off-edge tap on the circle, with each pin's displacement from the tap's first frame as
arrows."""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from edgetrace.shared.rig_messages import Pose
from edgetrace.sim.rig import SimRig, SimTap

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "docs" / "img" / "sim-taps.png"
ARROW_GAIN = 3.0


def _peak(tap: SimTap) -> int:
    disp = tap.pins_px - tap.pins_px[0]
    return int(np.argmax(np.linalg.norm(disp, axis=2).mean(axis=1)))


def write(out: Path = DEFAULT_OUT) -> Path:
    """Render the two taps and save the figure to ``out``."""
    with SimRig("circle", seed=0) as rig:
        taps = {
            "on the edge (x = 0 mm)": rig.tap(Pose(x_mm=0.0, y_mm=0.0)),
            "6 mm onto the object (x = -6 mm)": rig.tap(Pose(x_mm=-6.0, y_mm=0.0)),
            "6 mm off the edge (x = +6 mm)": rig.tap(Pose(x_mm=6.0, y_mm=0.0)),
        }
    fig, axes = plt.subplots(1, len(taps), figsize=(4.2 * len(taps), 4.6))
    for ax, (title, tap) in zip(axes, taps.items(), strict=True):
        k = _peak(tap)
        start, end = tap.pins_px[0], tap.pins_px[k]
        ax.imshow(tap.frames[k], cmap="gray", vmin=0, vmax=255)
        d = (end - start) * ARROW_GAIN
        ax.quiver(start[:, 0], start[:, 1], d[:, 0], -d[:, 1], color="tab:orange", angles="xy",
                  scale_units="xy", scale=1.0, width=0.004)
        mean = np.linalg.norm(end - start, axis=1).mean()
        ax.set_title(f"{title}\npeak frame {k}, mean |d| = {mean:.1f} px", fontsize=9)
        ax.set_axis_off()
    fig.suptitle(f"Simulated TacTip taps on the circle (edge along y; arrows ×{ARROW_GAIN:g})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(write(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_OUT))
