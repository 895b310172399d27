"""OnlineModel: the contract, the document round trip, bad input refused with nothing changed, concurrency."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.settings import ModelSettings
from edgetrace.shared.errors import Conflict, EdgetraceError, MessageError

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


def test_a_labelled_line_takes_the_same_path_as_add_line_with_its_r_given() -> None:
    s = sensor(seed=17)
    first, second = lines(s)
    ref = s.tap(0.0)
    located, labelled = OnlineModel(name="d"), OnlineModel(name="k")
    for model in (located, labelled):
        model.set_reference(ref)
    a = located.add_line(first, POSITIONS)
    b = labelled.add_labelled_line(first, POSITIONS - a.edge_mm)
    assert b.added and b.edge_mm == 0.0 and b.bracketed
    assert np.array_equal(b.r_mm, a.r_mm) and np.array_equal(b.dissimilarity, a.dissimilarity)
    assert b.phi == a.phi and b.revision == a.revision == 2
    c = located.add_line(second, POSITIONS)
    d = labelled.add_labelled_line(second, POSITIONS - c.edge_mm)
    assert (d.phi, d.revision) == (c.phi, c.revision)
    taxels, _ = probes(s)
    assert labelled.predict_batch(taxels) == located.predict_batch(taxels)
    assert [line.edge_mm for line in labelled.info().lines] == [0.0, 0.0]


def test_a_line_whose_edge_the_caller_gives_is_labelled_there_and_a_bad_edge_changes_nothing() -> None:
    s = sensor(seed=23)
    first, second = lines(s)
    model = OnlineModel(name="g")
    model.set_reference(s.tap(0.0))
    located = model.label_line(first, POSITIONS).edge_mm
    given = model.add_line(first, POSITIONS, located + 1.5)
    assert given.added and given.bracketed and given.edge_mm == located + 1.5
    assert np.allclose(given.r_mm, POSITIONS - (located + 1.5))
    assert model.info().lines[0].edge_mm == located + 1.5
    for bad in (float("nan"), float("inf"), "2.0", True):
        with pytest.raises(MessageError, match="edge_mm"):
            model.add_line(second, POSITIONS, bad)
    outside = model.add_line(second, POSITIONS, float(POSITIONS[-1]) + 1.0)  # not inside the line
    assert not outside.bracketed and not outside.added
    assert model.revision == 2 and model.info().n_lines == 1


def test_a_labelled_line_is_added_even_if_its_labels_do_not_cross_zero() -> None:
    s = sensor(seed=19)
    model = OnlineModel(name="k")
    model.set_reference(s.tap(0.0))
    r = np.linspace(2.0, 12.0, 11)
    res = model.add_labelled_line(s.line(r, 0.0), r)
    assert res.added and not res.bracketed and np.array_equal(res.r_mm, r)
    assert model.info().lines[0].bracketed is False


def test_labelled_lines_with_bad_labels_are_refused_naming_r_mm(trained: Trained) -> None:
    model = trained[0]
    doc = model.to_document()
    for r in (np.array([3.0, 2.0, 1.0]), np.array([0.0, np.nan, 1.0]), np.zeros(2)):
        with pytest.raises(MessageError) as err:
            model.add_labelled_line(np.zeros((3, 254)), r)
        assert err.value.field == "r_mm" and "r_mm must" in err.value.message
    assert model.to_document() == doc


def _explained_as_the_policy_did(model: OnlineModel, taxels: np.ndarray, positions: np.ndarray,
                                 within_mm: float, tolerance_mm: float) -> float | None:
    """The coordinator's skip-explained rule before label_line: locate_edge, then predict per near tap."""
    from edgetrace.services.model.dissimilarity import locate_edge

    edge = locate_edge(taxels, positions, _reference(model))
    if not edge.bracketed:
        return None
    labels = positions - edge.edge_mm
    near = np.abs(labels) <= within_mm
    for tap, label in zip(taxels[near], labels[near], strict=True):
        if not abs(model.predict(tap).r_mm - label) <= tolerance_mm:
            return None
    return float(edge.edge_mm)


def _reference(model: OnlineModel) -> np.ndarray:
    """The reference tap as the model holds it (bit for bit the tap given to set_reference)."""
    from edgetrace.services.model.state import ModelState

    return ModelState.from_document(model.to_document()).reference


def test_label_line_labels_without_changing_the_model_and_predicts_as_predict(trained: Trained) -> None:
    model = trained[0]
    s = sensor(seed=23)
    doc = model.to_document()
    decisions = []
    for edge, angle in ((0.6, 0.0), (-3.0, 0.2), (12.5, 0.0)):
        taxels = s.line(POSITIONS, edge, angle)
        labels = model.label_line(taxels, POSITIONS, predict_within_mm=5.0)
        assert labels.revision == model.revision == 3
        near = np.abs(labels.r_mm) <= 5.0
        assert near.any() and np.all(np.isnan(labels.predicted_r_mm[~near]))
        assert [labels.predicted_r_mm[i] for i in np.flatnonzero(near)] == [
            model.predict(taxels[i]).r_mm for i in np.flatnonzero(near)]
        for tolerance in (0.02, 0.3, 3.0):
            explained = labels.bracketed and bool(
                np.all(np.abs(labels.predicted_r_mm[near] - labels.r_mm[near]) <= tolerance))
            before = _explained_as_the_policy_did(model, taxels, POSITIONS, 5.0, tolerance)
            assert (labels.edge_mm if explained else None) == before
            decisions.append(explained)
        unpredicted = model.label_line(taxels, POSITIONS)
        assert np.all(np.isnan(unpredicted.predicted_r_mm)) and unpredicted.edge_mm == labels.edge_mm
    assert model.to_document() == doc
    assert decisions[1] and not decisions[0] and not any(decisions[6:])  # tight, loose, unbracketed


def test_label_line_on_a_model_with_only_its_reference_gives_the_labels_add_line_would() -> None:
    s = sensor(seed=29)
    model = OnlineModel(name="r")
    model.set_reference(s.tap(0.0))
    taxels = s.line(POSITIONS, 1.7)
    doc = model.to_document()
    labels = model.label_line(taxels, POSITIONS, predict_within_mm=100.0)
    assert labels.revision == 1 and np.all(np.isnan(labels.predicted_r_mm))
    assert model.to_document() == doc
    added = model.add_line(taxels, POSITIONS)
    assert (labels.edge_mm, labels.bracketed) == (added.edge_mm, added.bracketed)
    assert np.array_equal(labels.r_mm, added.r_mm)
    assert np.array_equal(labels.dissimilarity, added.dissimilarity)


@pytest.mark.parametrize("within", [-1.0, float("nan"), float("inf"), "5", True])
def test_label_line_refuses_a_bad_prediction_distance(within: object, trained: Trained) -> None:
    with pytest.raises(MessageError) as err:
        trained[0].label_line(lines(sensor())[0], POSITIONS, predict_within_mm=within)  # type: ignore[arg-type]
    assert err.value.field == "predict_within_mm"


@pytest.mark.parametrize("case", sorted(BAD_LINES))
def test_label_line_refuses_bad_lines(case: str, trained: Trained) -> None:
    with pytest.raises(MessageError) as err:
        trained[0].label_line(*BAD_LINES[case], predict_within_mm=5.0)
    assert err.value.field in ("taxels", "positions_mm")
