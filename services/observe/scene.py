"""A run's events drawn as Foxglove scene entities (foxglove.SceneUpdate), in the paper's colours: the
true outline grey, taps red, moves blue, edge estimates black, lines green (added to the model) or orange
(not). The work frame is in metres (1 mm = 0.001), as Foxglove expects; the taxel field is in the
``tactip`` frame, one unit per 1000 camera pixels, each pin's displacement drawn ``ARROW_GAIN`` times."""

from __future__ import annotations

import math

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

from edgetrace.services.observe.topics import TACTIP_FRAME, WORK_FRAME
from edgetrace.shared.run_events import EdgeDone, LineDone, RunStart, TapDone

MM = 0.001
PX = 0.001
ARROW_GAIN = 4.0
GREY = Color(r=0.6, g=0.6, b=0.6, a=1.0)
RED = Color(r=0.9, g=0.1, b=0.1, a=1.0)
BLUE = Color(r=0.12, g=0.47, b=0.71, a=0.8)
BLACK = Color(r=0.0, g=0.0, b=0.0, a=1.0)
GREEN = Color(r=0.1, g=0.6, b=0.2, a=1.0)
ORANGE = Color(r=1.0, g=0.5, b=0.0, a=1.0)


def _point(x_mm: float, y_mm: float, z_mm: float = 0.0) -> Point3:
    return Point3(x=x_mm * MM, y=y_mm * MM, z=z_mm * MM)


def _yaw(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _entity(entity_id: str, stamp_s: float, frame: str = WORK_FRAME, **primitives: object) -> SceneEntity:
    return SceneEntity(timestamp=Timestamp.from_epoch_secs(stamp_s), frame_id=frame, id=entity_id,
                       **primitives)  # type: ignore[arg-type]


def _update(*entities: SceneEntity) -> SceneUpdate:
    return SceneUpdate(entities=list(entities))


def outline(start: RunStart, stamp_s: float) -> SceneUpdate | None:
    """The true outline as a closed grey line (None when the rig does not know it)."""
    if start.outline_mm is None:
        return None
    pts = [_point(float(x), float(y)) for x, y in start.outline_mm.numpy()]
    line = LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=2.0, scale_invariant=True,
                         points=pts, color=GREY)
    return _update(_entity("outline", stamp_s, lines=[line]))


def tap(t: TapDone, previous: TapDone | None, stamp_s: float) -> SceneUpdate:
    """The tap as a red marker, the move from the previous tap in blue, and the sensor's pose as an arrow
    along its θ (replaced at every tap)."""
    x, y, th = t.reached.x_mm, t.reached.y_mm, t.reached.theta_rad
    cube = CubePrimitive(pose=Pose(position=Vector3(x=x * MM, y=y * MM, z=0.0), orientation=_yaw(th)),
                         size=Vector3(x=0.6 * MM, y=0.6 * MM, z=0.6 * MM), color=RED)
    entities = [_entity(f"tap/{t.index}", stamp_s, cubes=[cube])]
    if previous is not None:
        move = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=1.0, scale_invariant=True,
                             points=[_point(previous.reached.x_mm, previous.reached.y_mm), _point(x, y)],
                             color=BLUE)
        entities.append(_entity(f"move/{t.index}", stamp_s, lines=[move]))
    sensor = ArrowPrimitive(pose=Pose(position=Vector3(x=x * MM, y=y * MM, z=0.0), orientation=_yaw(th)),
                            shaft_length=6 * MM, shaft_diameter=0.5 * MM, head_length=2 * MM,
                            head_diameter=1.5 * MM, color=RED)
    entities.append(_entity("sensor", stamp_s, arrows=[sensor]))
    return _update(*entities)


def edge(e: EdgeDone, index: int, previous: EdgeDone | None, stamp_s: float) -> SceneUpdate:
    """The edge estimate as a black marker joined to the previous one."""
    cube = CubePrimitive(pose=Pose(position=Vector3(x=e.x_mm * MM, y=e.y_mm * MM, z=0.0)),
                         size=Vector3(x=1.0 * MM, y=1.0 * MM, z=1.0 * MM), color=BLACK)
    lines = []
    if previous is not None:
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=2.0, scale_invariant=True,
                                   points=[_point(previous.x_mm, previous.y_mm), _point(e.x_mm, e.y_mm)],
                                   color=BLACK))
    return _update(_entity(f"edge/{index}", stamp_s, cubes=[cube], lines=lines))


def line(ln: LineDone, index: int, stamp_s: float) -> SceneUpdate:
    """A line of taps: its extent along its direction, green if the model took it, orange if not, with
    the edge found on it marked across."""
    c, d = np.asarray(ln.centre_mm, dtype=float), np.asarray(ln.direction, dtype=float)
    ends = [c + p * d for p in (min(ln.positions_mm), max(ln.positions_mm))]
    colour = GREEN if ln.added else ORANGE
    along = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=1.5, scale_invariant=True,
                          points=[_point(*ends[0]), _point(*ends[1])], color=colour)
    at = c + ln.edge_mm * d
    across = np.array([-d[1], d[0]]) * 2.0
    mark = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=3.0, scale_invariant=True,
                         points=[_point(*(at - across)), _point(*(at + across))], color=colour)
    return _update(_entity(f"line/{index}", stamp_s, lines=[along, mark]))


def taxel_field(t: TapDone, pins_px: np.ndarray, stamp_s: float) -> SceneUpdate:
    """Each pin's displacement at the tap's peak frame as an arrow from its neutral place (image pixels,
    y down in the image drawn up: the camera's view seen from above)."""
    values = t.taxels.numpy().astype(float)
    n = len(values) // 2
    dx, dy = values[:n], values[n:]
    arrows = []
    for (px, py), ux, uy in zip(pins_px[:n], dx, dy, strict=False):
        length = math.hypot(ux, uy) * ARROW_GAIN
        yaw = math.atan2(-uy, ux)
        arrows.append(ArrowPrimitive(
            pose=Pose(position=Vector3(x=px * PX, y=-py * PX, z=0.0), orientation=_yaw(yaw)),
            shaft_length=max(length - 2.0, 0.0) * PX, shaft_diameter=1.0 * PX,
            head_length=min(length, 2.0) * PX, head_diameter=3.0 * PX, color=RED))
    return _update(_entity("taxels", stamp_s, frame=TACTIP_FRAME, arrows=arrows))
