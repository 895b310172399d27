"""Fitting data drawn from the GP itself: θ and φ recovered; held-out taps located well below the spacing."""

from __future__ import annotations

import numpy as np

from edgetrace.services.model import gplvm, labelling
from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.kernel import Hyper, cross
from edgetrace.services.model.predict import Predictor

TRUE = Hyper.of(4.0, 3.0, 1.0)
SIGMA_N = 1.0
PHI = np.array([0.4, 1.4, -0.8, 2.2])
R = np.linspace(-10, 10, 21)
SPACING = float(R[1] - R[0])


def _draw(seed: int) -> tuple[Dataset, np.ndarray, np.ndarray]:
    """Reference (0, 0), four lines of 21 taps, and 40 held-out taps, drawn jointly from the GP."""
    rng = np.random.default_rng(seed)
    train = np.vstack([[0.0, 0.0]] + [np.column_stack([R, np.full(len(R), p)]) for p in PHI])
    held = np.column_stack([rng.uniform(-8, 8, 40), rng.choice(PHI, 40)])
    x = np.vstack([train, held])
    k = cross(TRUE, x, x) + SIGMA_N**2 * np.eye(len(x))
    y = np.linalg.cholesky(k) @ rng.normal(size=(len(x), 254))
    n = len(train)
    line = np.concatenate([[REFERENCE_LINE], np.repeat(np.arange(len(PHI)), len(R))])
    return Dataset(train, y[:n], line), held, y[n:]


def _grow(data: Dataset) -> gplvm.Fit:
    """The online procedure with the true r labels: each line's φ searched, then a warm refit."""
    grown = Dataset(data.x[:1], data.y[:1], data.line[:1])
    hyper, phis = None, np.zeros(0)
    for j in range(len(PHI)):
        rows = data.line == j
        r, y = data.x[rows, 0], data.y[rows]
        start = gplvm.initial_hyper(r, y, SIGMA_N) if hyper is None else hyper
        seen = gplvm.tap_phi(grown.line, phis)
        lo = 0.0 if j == 0 else float(seen.min()) - labelling.PHI_REACH
        psi = labelling.search_phi(labelling.Conditional.of(start, SIGMA_N, grown), r, y, lo,
                                   float(seen.max()) + labelling.PHI_REACH)
        grown = grown.appended(np.column_stack([r, np.full(len(r), psi)]), y, np.full(len(r), j))
        fit = gplvm.refit(grown, SIGMA_N, start, np.append(phis, psi))
        hyper, phis = fit.hyper, fit.line_phi
        grown = grown.with_phi(gplvm.tap_phi(grown.line, phis))
    return fit


def test_hyperparameters_and_phi_are_recovered() -> None:
    data, _, _ = _draw(seed=1)
    fit = _grow(data)
    assert abs(fit.hyper.sigma_f / TRUE.sigma_f - 1) < 0.1
    assert abs(fit.hyper.l_r / TRUE.l_r - 1) < 0.1
    np.testing.assert_allclose(fit.line_phi, PHI, atol=0.15)
    truth = gplvm.fit(data, SIGMA_N, TRUE, PHI)
    assert fit.log_likelihood >= truth.log_likelihood - 1e-3 * abs(truth.log_likelihood)


def test_held_out_taps_are_located_well_below_the_tap_spacing() -> None:
    data, held_x, held_y = _draw(seed=2)
    fit = _grow(data)
    model = data.with_phi(gplvm.tap_phi(data.line, fit.line_phi))
    predictor = Predictor.build(fit.hyper, SIGMA_N, model, 15.0)
    est = predictor.estimate_batch(held_y)
    r_err = np.abs([e.r_mm for e in est] - held_x[:, 0])
    assert np.median(r_err) < 0.25 * SPACING
    assert np.mean(r_err) < 0.4 * SPACING
    phi_err = np.abs([e.phi for e in est] - held_x[:, 1])
    assert np.median(phi_err) < 0.2
    assert all(0 < e.r_sd_mm < 5 for e in est)
