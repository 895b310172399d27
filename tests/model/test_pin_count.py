"""A model is built for its reference tap's taxel count (2 × pins): a 331-pin tip end to end, and taps of
another tip refused with both counts named and nothing changed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.server import ModelServer
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.synthetic import EdgeSensor, hex_pins
from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import Array, decode, encode
from edgetrace.shared.model_messages import (
    AddLineRequest,
    LabelLineRequest,
    PredictBatchRequest,
    PredictRequest,
    SetReferenceRequest,
)

from .helpers import LINES, POSITIONS

PINS = 331


def _sensor(pins: int, seed: int) -> EdgeSensor:
    return EdgeSensor(noise_px=1.0, seed=seed, pins=hex_pins(pins))


def test_hex_pins_of_any_count_are_distinct_nearest_first_and_fill_the_disc() -> None:
    big, small = hex_pins(PINS), hex_pins(127)
    assert big.shape == (PINS, 2) and small.shape == (127, 2)
    np.testing.assert_allclose(big[:127] / np.max(np.hypot(*big[:127].T)), small / 10.0, rtol=0, atol=1e-12)
    assert len({tuple(p) for p in np.round(big, 9)}) == PINS
    assert float(np.max(np.hypot(*big.T))) == pytest.approx(10.0)


def test_a_331_pin_model_learns_predicts_labels_and_reloads() -> None:
    s = _sensor(PINS, seed=2)
    model = OnlineModel(name="big")
    model.set_reference(s.tap(0.0))
    assert model.n_taxels == 2 * PINS
    for edge, angle in LINES[:2]:
        assert model.add_line(s.line(POSITIONS, edge, angle), POSITIONS).added
    known = np.linspace(-9.0, 9.0, 13)
    assert model.add_labelled_line(s.line(known, 0.0, 0.2), known).added
    r = np.linspace(-7.0, 7.0, 8)
    taps = np.array([s.tap(float(v)) for v in r])
    preds = model.predict_batch(taps)
    assert np.mean(np.abs([p.r_mm for p in preds] - r)) < 1.0
    labels = model.label_line(s.line(POSITIONS, 1.0), POSITIONS, predict_within_mm=4.0)
    assert labels.bracketed and abs(labels.edge_mm - 1.0) < 1.0
    near = np.abs(labels.r_mm) <= 4.0
    assert np.all(np.abs(labels.predicted_r_mm[near] - labels.r_mm[near]) < 2.0)
    reloaded = OnlineModel.from_document(model.to_document())
    assert reloaded.n_taxels == 2 * PINS and reloaded.predict_batch(taps) == preds
    assert model.info().n_taps == 1 + 2 * len(POSITIONS) + len(known)


def _refusals(model: OnlineModel, width: int) -> dict[str, object]:
    line = np.zeros((len(POSITIONS), width))
    return {
        "add_line": lambda: model.add_line(line, POSITIONS),
        "add_labelled_line": lambda: model.add_labelled_line(line, POSITIONS),
        "label_line": lambda: model.label_line(line, POSITIONS, predict_within_mm=5.0),
        "predict": lambda: model.predict(np.zeros(width)),
        "predict_batch": lambda: model.predict_batch(np.zeros((2, width))),
    }


@pytest.mark.parametrize(("own", "other"), [(127, PINS), (PINS, 127), (127, 126)])
def test_taps_of_another_tip_are_refused_naming_the_field_and_both_counts(own: int, other: int) -> None:
    s = _sensor(own, seed=3)
    model = OnlineModel(name="m")
    model.set_reference(s.tap(0.0))
    model.add_line(s.line(POSITIONS, 0.5), POSITIONS)
    doc = model.to_document()
    for op, call in _refusals(model, 2 * other).items():
        with pytest.raises(MessageError) as err:
            call()  # type: ignore[operator]
        assert err.value.field == "taxels", op
        assert f"{2 * own} values per tap ({own} pins" in err.value.message, op
        assert f"got {2 * other} ({other} pins)" in err.value.message, op
    assert model.to_document() == doc


@pytest.mark.parametrize("width", [0, 1, 253])
def test_a_reference_that_is_not_dx_dy_pairs_is_refused(width: int) -> None:
    model = OnlineModel(name="odd")
    with pytest.raises(MessageError, match="even number of values per tap") as err:
        model.set_reference(np.ones(width))
    assert err.value.field == "taxels"
    with pytest.raises(ValueError, match="even number of values per tap"):
        SetReferenceRequest(taxels=Array.of(np.ones(width)))


def test_a_331_pin_model_through_the_server(tmp_path: Path) -> None:
    server = ModelServer(ModelSettings(store_dir=str(tmp_path)))
    s = _sensor(PINS, seed=5)
    other = _sensor(127, seed=5)
    server.set_reference("big", decode(encode(SetReferenceRequest(taxels=Array.of(s.tap(0.0)))),
                                       SetReferenceRequest))
    server.set_reference("std", SetReferenceRequest(taxels=Array.of(other.tap(0.0))))
    for edge, angle in LINES[:2]:
        line = AddLineRequest(taxels=Array.of(s.line(POSITIONS, edge, angle)),
                              positions_mm=Array.of(POSITIONS))
        assert server.add_line("big", decode(encode(line), AddLineRequest)).added
    tap = s.tap(2.0)
    reply = server.predict("big", PredictRequest(taxels=Array.of(tap)))
    assert abs(reply.r_mm - 2.0) < 1.0 and reply.revision == 3
    batch = server.predict_batch("big", PredictBatchRequest(taxels=Array.of(tap[None, :])))
    assert batch.r_mm.numpy()[0] == reply.r_mm
    request = LabelLineRequest(taxels=Array.of(s.line(POSITIONS, 0.0)), positions_mm=Array.of(POSITIONS),
                               predict_within_mm=3.0)
    labels = server.label_line("big", decode(encode(request), LabelLineRequest))
    assert labels.bracketed and labels.revision == 3
    files = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(MessageError, match="254 values per tap"):
        server.label_line("std", LabelLineRequest(taxels=Array.of(s.line(POSITIONS, 0.0)),
                                                  positions_mm=Array.of(POSITIONS)))
    with pytest.raises(MessageError, match="662 values per tap"):
        server.add_line("big", AddLineRequest(taxels=Array.of(other.line(POSITIONS, 0.0)),
                                              positions_mm=Array.of(POSITIONS)))
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == files
    again = ModelServer(ModelSettings(store_dir=str(tmp_path)))
    assert again.predict("big", PredictRequest(taxels=Array.of(tap))) == reply
