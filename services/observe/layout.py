"""The Foxglove layout of a run (docs/foxglove/edgetrace.json), built with foxglove-sdk's layout types so
its topic names are the observer's own: the work scene, the camera, the taxel field, the predictions, the
phase and the latest tap. ``python -m edgetrace.services.observe.layout`` rewrites the file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from edgetrace.services.observe.topics import IMAGE, SCENE, TACTIP_FRAME, TAXELS, WORK_FRAME, event_topic

LAYOUT = Path("docs/foxglove/edgetrace.json")


def _scene(frame: str, topic: str, distance: float, title: str) -> fl.ThreeDeePanel:
    camera = fl.ThreeDeeCameraState(distance=distance, perspective=False, phi=0.0)
    visible = fl.BaseRendererBaseSettings(visible=True)
    return fl.ThreeDeePanel(title=title, config=fl.ThreeDeeConfig(
        follow_tf=frame, camera_state=camera, topics={topic: visible}))  # type: ignore[dict-item]


def _plot() -> fl.PlotPanel:
    pred = event_topic("prediction")
    return fl.PlotPanel(title="prediction per tap", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"{pred}.r_mm", label="r (mm)"),
        fl.PlotSeries(value=f"{pred}.r_sd_mm", label="r uncertainty (mm)"),
        fl.PlotSeries(value=f"{pred}.phi", label="φ"),
    ], show_legend=True))


def layout() -> fl.Layout:
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=_scene(WORK_FRAME, SCENE, 0.25, "trace (work frame)")),
        fl.SplitItem(proportion=1, content=_plot()),
    ])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=fl.ImagePanel(title="camera", config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(image_topic=IMAGE)))),
        fl.SplitItem(proportion=2, content=_scene(TACTIP_FRAME, TAXELS, 0.5, "taxel displacements (×4)")),
        fl.SplitItem(proportion=1, content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(
            topic_path=event_topic("phase")))),
        fl.SplitItem(proportion=1, content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(
            topic_path=event_topic("end")))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))


def layout_text() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(layout_text())
    print(f"wrote {path}")
