"""An OnlineModel that can also take a line whose r labels are known (the paper's offline dataset, where
the robot tapped at known offsets from the edge): the line is not located by dissimilarity, but φ is
still searched and θ and every φ refitted exactly as ``OnlineModel.add_line`` does."""

from __future__ import annotations

import time

import numpy as np

from services.model import labelling
from services.model.dataset import check_line
from services.model.dissimilarity import EdgeEstimate, dissimilarity
from services.model.online import LineResult, OnlineModel
from services.model.state import ModelState
from shared.model_messages import LineRecord


class KnownLabelModel(OnlineModel):
    """``OnlineModel`` plus ``add_known_line`` (taps labelled r = their known offset from the edge, mm)."""

    def add_known_line(self, taxels: object, r_mm: object) -> LineResult:
        """Add a line with r known (increasing, mm from the edge); φ is searched, then the refit."""
        y, r = check_line(taxels, r_mm)
        with self._lock:
            live = self._current()
            state = live.state
            d = dissimilarity(y, state.reference)
            edge = EdgeEstimate(edge_mm=0.0, bracketed=bool(r[0] < 0.0 < r[-1]),
                                nearest_index=int(np.argmin(np.abs(r))), dissimilarity=d)
            lab = labelling.add_line(state.data, state.hyper, state.line_phi, state.sigma_n, y, r, edge,
                                     live.predictor)
            now = time.time()
            old = [LineRecord(phi=float(phi), edge_mm=rec.edge_mm, bracketed=rec.bracketed, taps=rec.taps,
                              added_s=rec.added_s)
                   for rec, phi in zip(state.lines, lab.fit.line_phi[:-1], strict=True)]
            new = LineRecord(phi=float(lab.fit.line_phi[-1]), edge_mm=0.0, bracketed=edge.bracketed,
                             taps=len(r), added_s=now)
            after = self._commit(ModelState(state.name, state.sigma_n, lab.data, lab.fit.hyper, (*old, new),
                                           state.revision + 1, state.created_s, now))
        return LineResult(0.0, new.phi, edge.bracketed, True, after.state.revision, len(r), r, d)
