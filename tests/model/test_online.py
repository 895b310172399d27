"""OnlineModel: the contract, the document round trip, bad input refused with nothing changed, concurrency."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from services.model.online import OnlineModel
from services.model.settings import ModelSettings
from shared.errors import Conflict, EdgetraceError, MessageError

from .helpers import POSITIONS, lines, probes, sensor

Trained = tuple[OnlineModel, np.ndarray, np.ndarray]


@pytest.fixture(scope="module")
def trained() -> Trained:
    s = sensor()
    model = OnlineModel(ModelSettings(), name="t")
    model.set_reference(s.tap(0.0))
    for line in lines(s):
        model.add_line(line, POSITIONS)
    taxels, r = probes(s)
    return model, taxels, r


def test_a_model_learns_lines_and_locates_taps(trained: Trained) -> None:
    model, taxels, r = trained
    assert model.revision == 3
    info = model.info()
    assert (info.n_taps, info.n_lines) == (43, 2)
    assert info.sigma_f is not None and info.l_r_mm is not None and info.l_phi == 1.0
    preds = model.predict_batch(taxels)
    errors = np.abs([p.r_mm for p in preds] - r)
    assert np.mean(errors) < 1.0
    single = model.predict(taxels[0])
    assert (single.r_mm, single.phi, single.revision) == (preds[0].r_mm, preds[0].phi, 3)
    assert single.r_sd_mm > 0


def test_add_line_reports_the_edge_and_phi() -> None:
    s = sensor(seed=3)
    model = OnlineModel(name="e")
    model.set_reference(s.tap(0.0))
    res = model.add_line(s.line(POSITIONS, 2.4), POSITIONS)
    assert res.added and res.bracketed and res.revision == 2
    assert abs(res.edge_mm - 2.4) < 1.0
    np.testing.assert_allclose(res.r_mm, POSITIONS - res.edge_mm)
    assert res.phi == model.info().lines[0].phi


def test_an_unbracketed_line_is_reported_and_not_added() -> None:
    s = sensor(seed=5)
    model = OnlineModel(name="u")
    model.set_reference(s.tap(0.0))
    doc = model.to_document()
    res = model.add_line(s.line(POSITIONS, 16.0), POSITIONS)
    assert not res.bracketed and not res.added and res.revision == 1
    assert model.to_document() == doc
    permissive = OnlineModel(ModelSettings(add_unbracketed=True), name="p")
    permissive.set_reference(s.tap(0.0))
    assert permissive.add_line(s.line(POSITIONS, 16.0), POSITIONS).added


def test_document_round_trip_predicts_to_the_bit(trained: Trained) -> None:
    model, taxels, _ = trained
    copy = OnlineModel.from_document(model.to_document())
    assert copy.revision == model.revision and copy.to_document() == model.to_document()
    assert copy.predict_batch(taxels) == model.predict_batch(taxels)


BAD_LINES = {
    "wrong dimensions": (np.zeros((5, 253)), POSITIONS[:5]),
    "NaN": (np.full((5, 254), np.nan), POSITIONS[:5]),
    "inf position": (np.zeros((5, 254)), np.array([0, 1, 2, np.inf, 4.0])),
    "empty line": (np.zeros((0, 254)), np.zeros(0)),
    "one-tap line": (np.zeros((1, 254)), np.zeros(1)),
    "positions not increasing": (np.zeros((5, 254)), np.array([0, 1, 1, 2, 3.0])),
    "one position per tap": (np.zeros((5, 254)), POSITIONS[:4]),
}


@pytest.mark.parametrize("case", sorted(BAD_LINES))
def test_bad_lines_are_refused_and_change_nothing(case: str, trained: Trained) -> None:
    model = trained[0]
    doc = model.to_document()
    with pytest.raises(MessageError) as err:
        model.add_line(*BAD_LINES[case])
    assert err.value.field in ("taxels", "positions_mm") and "must" in err.value.message
    assert model.to_document() == doc


@pytest.mark.parametrize("taxels", [np.zeros(253), np.zeros((2, 254)), np.array([np.inf] * 254), "abc"])
def test_bad_taps_are_refused(taxels: object, trained: Trained) -> None:
    with pytest.raises(MessageError):
        trained[0].predict(taxels)


def test_state_errors_are_clear() -> None:
    model = OnlineModel(name="s")
    with pytest.raises(Conflict, match="no reference"):
        model.predict(np.zeros(254))
    with pytest.raises(Conflict, match="no reference"):
        model.add_line(np.zeros((3, 254)), [0.0, 1.0, 2.0])
    model.set_reference(np.ones(254))
    with pytest.raises(Conflict, match="add a line"):
        model.predict(np.zeros(254))
    with pytest.raises(Conflict, match="already has a reference"):
        model.set_reference(np.ones(254))


def test_truncated_or_foreign_documents_are_refused(trained: Trained) -> None:
    doc = trained[0].to_document()
    for bad in (doc[: len(doc) // 2], doc[:-1], b"", b"\x81\xa1v\x01"):
        with pytest.raises(EdgetraceError):
            OnlineModel.from_document(bad)


def test_a_predict_during_add_line_sees_the_old_or_the_new_revision() -> None:
    s = sensor(seed=11)
    model = OnlineModel(name="c")
    model.set_reference(s.tap(0.0))
    first, second = lines(s)
    model.add_line(first, POSITIONS)
    tap = s.tap(1.0)
    old = model.predict(tap)
    seen: list[tuple[int, float]] = []
    done = threading.Event()

    def reader() -> None:
        while not done.is_set():
            p = model.predict(tap)
            seen.append((p.revision, p.r_mm))

    thread = threading.Thread(target=reader)
    thread.start()
    try:
        model.add_line(second, POSITIONS)
    finally:
        done.set()
        thread.join()
    new = model.predict(tap)
    assert seen and {rev for rev, _ in seen} <= {old.revision, new.revision}
    assert all(r == (old.r_mm if rev == old.revision else new.r_mm) for rev, r in seen)


def test_a_reloaded_model_adds_a_line_exactly_as_the_live_one() -> None:
    s = sensor(seed=13)
    first, second = lines(s)
    live = OnlineModel(name="l")
    live.set_reference(s.tap(0.0))
    live.add_line(first, POSITIONS)
    reloaded = OnlineModel.from_document(live.to_document())
    a, b = live.add_line(second, POSITIONS), reloaded.add_line(second, POSITIONS)
    assert (a.edge_mm, a.phi, a.revision) == (b.edge_mm, b.phi, b.revision)
    assert [line.phi for line in live.info().lines] == [line.phi for line in reloaded.info().lines]
    taxels, _ = probes(s)
    assert live.predict_batch(taxels) == reloaded.predict_batch(taxels)
