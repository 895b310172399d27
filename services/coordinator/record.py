"""The record of one run: every tap, every line offered to the model, every edge estimate, timings, the
settings and the seed. Saved as ``run.json`` (everything readable) plus ``taps.npz`` (the arrays), and
loaded back into the same objects."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgetrace.shared.errors import ConfigError

RECORD_JSON = "run.json"
RECORD_NPZ = "taps.npz"
FORMAT = 1


@dataclass
class TapRecord:
    """One tap: where it was asked for and reached, what the model said, and why it was taken."""

    index: int
    tap_id: int
    phase: str
    step: int
    commanded: tuple[float, float, float]
    reached: tuple[float, float, float]
    taxels: np.ndarray
    pins_found: int
    started_s: float
    ended_s: float
    r_mm: float | None = None
    phi: float | None = None
    r_sd_mm: float | None = None
    revision: int | None = None


@dataclass
class CollectedLine:
    """A line of taps along a direction, labelled by the dissimilarity minimum and offered to the model."""

    step: int
    phase: str
    taps: list[int]
    centre: tuple[float, float]
    direction: tuple[float, float]
    positions_mm: list[float]
    edge_mm: float
    phi: float
    bracketed: bool
    added: bool
    revision: int
    contact: str = ""
    """"none" (every tap over free space), "all" (every tap on the object) or "edge" (both)."""
    labels: str = ""
    """How its edge was placed when it was added: "" by the model (dissimilarity to the reference), "energy"
    by the coordinator from the line's pin energy (rules.EnergyLabels), given to the model as edge_mm."""


@dataclass
class EdgeRecord:
    """One estimate of where the edge is, and how it was found ("line" or "prediction")."""

    step: int
    x_mm: float
    y_mm: float
    source: str


@dataclass
class RunRecord:
    settings: dict[str, Any]
    seed: int | None = None
    stimulus: str | None = None
    rig: str = "sim"
    model: str = ""
    sensor: dict[str, Any] | None = None
    """The simulated sensor's profile when the rig reported one (None on a real rig)."""
    calibration: dict[str, Any] = field(default_factory=dict)
    """What the run measured of its sensor at bootstrap: σn, the pin-movement levels, the taps it took."""
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    taps: list[TapRecord] = field(default_factory=list)
    lines: list[CollectedLine] = field(default_factory=list)
    edges: list[EdgeRecord] = field(default_factory=list)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    """What a trace started again abandoned: its start, calibration, lines and edges, and why."""
    steps: int = 0
    completed: bool = False
    reason: str = ""
    started_s: float = 0.0
    ended_s: float = 0.0
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def wall_s(self) -> float:
        return max(0.0, self.ended_s - self.started_s)

    @property
    def lines_added(self) -> int:
        return sum(1 for line in self.lines if line.added)

    @property
    def taps_in_model(self) -> int:
        """Taps the model holds: the reference tap plus every line it accepted."""
        return (1 if self.taps else 0) + sum(len(line.taps) for line in self.lines if line.added)

    def edge_points(self) -> np.ndarray:
        return np.array([[e.x_mm, e.y_mm] for e in self.edges], dtype=float).reshape(-1, 2)

    def tap_points(self) -> np.ndarray:
        return np.array([t.reached[:2] for t in self.taps], dtype=float).reshape(-1, 2)

    def save(self, out_dir: str | Path) -> Path:
        """Write run.json and taps.npz into ``out_dir`` (created if needed); returns the json path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        taxels = np.array([t.taxels for t in self.taps], dtype=float) if self.taps else np.zeros((0, 0))
        np.savez_compressed(out / RECORD_NPZ, taxels=taxels, commanded=_poses(self.taps, "commanded"),
                            reached=_poses(self.taps, "reached"), edges=self.edge_points())
        doc = self._header()
        doc["taps"] = [{k: v for k, v in asdict(t).items() if k != "taxels"} for t in self.taps]
        path = out / RECORD_JSON
        path.write_text(json.dumps(doc, indent=1, default=_json_default, allow_nan=False))
        return path

    def _header(self) -> dict[str, Any]:
        head = {k: v for k, v in asdict(self).items() if k not in ("taps",)}
        head.update(format=FORMAT, wall_s=self.wall_s, lines_added=self.lines_added,
                    taps_in_model=self.taps_in_model)
        return head

    @classmethod
    def load(cls, out_dir: str | Path) -> RunRecord:
        """Read a record saved by ``save``; a missing or corrupt file raises ConfigError saying which."""
        out = Path(out_dir)
        doc = _read_json(out / RECORD_JSON)
        arrays = _read_npz(out / RECORD_NPZ)
        try:
            return cls._from(doc, arrays)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{out / RECORD_JSON} is not a run record: {exc!r}") from exc

    @classmethod
    def _from(cls, doc: dict[str, Any], arrays: dict[str, np.ndarray]) -> RunRecord:
        if doc.get("format") != FORMAT:
            raise ValueError(f"format must be {FORMAT}; got {doc.get('format')!r}")
        taxels = arrays["taxels"]
        if taxels.ndim != 2 or len(taxels) != len(doc["taps"]):
            raise ValueError(f"taxels shape {taxels.shape} does not match {len(doc['taps'])} taps")
        taps = [TapRecord(**{**t, "commanded": tuple(t["commanded"]), "reached": tuple(t["reached"]),
                             "taxels": taxels[i]}) for i, t in enumerate(doc["taps"])]
        lines = [CollectedLine(**{**ln, "centre": tuple(ln["centre"]), "direction": tuple(ln["direction"])})
                 for ln in doc["lines"]]
        edges = [EdgeRecord(**e) for e in doc["edges"]]
        fields = {k: doc[k] for k in ("settings", "seed", "stimulus", "rig", "model", "steps", "completed",
                                      "reason", "started_s", "ended_s", "timings_s")}
        return cls(**fields, sensor=doc.get("sensor"), calibration=doc.get("calibration", {}),
                   start=tuple(doc["start"]), taps=taps, lines=lines, edges=edges,
                   restarts=list(doc.get("restarts", [])))


def _poses(taps: list[TapRecord], which: str) -> np.ndarray:
    return np.array([getattr(t, which) for t in taps], dtype=float).reshape(-1, 3)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot save {type(value).__name__} in a run record")


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"no run record at {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path} is not readable JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"{path} must hold a JSON object; got {type(doc).__name__}")
    return doc


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in ("taxels", "commanded", "reached", "edges")}
    except FileNotFoundError:
        raise ConfigError(f"no tap arrays at {path}") from None
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{path} is not a run record's arrays: {exc}") from exc
    if not np.all(np.isfinite(arrays["taxels"])):
        raise ConfigError(f"{path}: taxels hold non-finite values")
    return arrays


def finite_or_none(value: float | None) -> float | None:
    """A JSON-safe float (NaN and inf become None)."""
    return None if value is None or not math.isfinite(value) else float(value)
