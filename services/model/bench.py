"""Benchmark section "model": predict and add_line against model size, through zenoh vs in process,
and side by side with GPy's infer_newX on the same trained model. One BLAS thread, as in the service.

Models are grown from the synthetic edge sensor (edgetrace.services.model.synthetic): up to 200 taps line by
line through OnlineModel.add_line exactly as online; for 500 and 1000 taps the lines are labelled with their
true r and a φ from their angle and θ fitted once (growing a 1000-tap model line by line takes minutes).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from threadpoolctl import threadpool_limits

from edgetrace.services.model import gplvm
from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.state import ModelState
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared.bench import Measurement, summarise, time_calls

SECTION = "model"
SIZES = (22, 106, 200, 500, 1000)
GROWN_UP_TO = 200
POSITIONS = np.linspace(-10.0, 10.0, 21)
ANGLE_STEP = 0.15


def _line_plan(n: int) -> list[int]:
    """Taps per line so that the reference plus the lines hold n taps (21 per line, the last shorter)."""
    left, plan = n - 1, []
    while left > 0:
        plan.append(min(21, left))
        left -= plan[-1]
    return plan


def _angle(j: int) -> float:
    return ANGLE_STEP * ((j + 1) // 2) * (1 if j % 2 else -1)


def grown_model(n: int, sensor: EdgeSensor) -> OnlineModel:
    """An OnlineModel of n taps, grown line by line (n ≤ 200) or labelled with the truth (larger)."""
    settings = ModelSettings()
    model = OnlineModel(settings, name=f"bench{n}")
    ref = sensor.tap(0.0)
    if n <= GROWN_UP_TO:
        model = OnlineModel(ModelSettings(add_unbracketed=True), name=f"bench{n}")
        model.set_reference(ref)
        for j, k in enumerate(_line_plan(n)):
            positions = np.linspace(-10.0, 10.0, k) if k >= 3 else np.array([-1.0, 0.0, 1.0])[:k]
            model.add_line(sensor.line(positions, 0.0, _angle(j)), positions)
        return model
    xs, ys, ids = [np.zeros((1, 2))], [ref[None, :]], [np.array([REFERENCE_LINE])]
    for j, k in enumerate(_line_plan(n)):
        r = np.linspace(-10.0, 10.0, k)
        xs.append(np.column_stack([r, np.full(k, _angle(j) / 0.3)]))
        ys.append(sensor.line(r, 0.0, _angle(j)))
        ids.append(np.full(k, j))
    data = Dataset(np.vstack(xs), np.vstack(ys), np.concatenate(ids))
    phis = np.array([_angle(j) / 0.3 for j in range(len(_line_plan(n)))])
    start = gplvm.initial_hyper(data.x[1:22, 0], data.y[1:22], settings.sigma_n)
    fit = gplvm.fit(data, settings.sigma_n, start, phis, max_iter=25)
    from edgetrace.shared.model_messages import LineRecord

    lines = tuple(LineRecord(phi=float(p), edge_mm=0.0, bracketed=True, taps=k, added_s=0.0)
                  for p, k in zip(fit.line_phi, _line_plan(n), strict=True))
    state = ModelState(model.name, settings.sigma_n, data.with_phi(gplvm.tap_phi(data.line, fit.line_phi)),
                       fit.hyper, lines, len(lines) + 1, 0.0, 0.0)
    return OnlineModel.from_document(state.to_document(), settings)


def _probes(sensor: EdgeSensor, count: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(123)
    r = rng.uniform(-8.0, 8.0, count)
    return np.array([sensor.tap(float(v), float(rng.uniform(-0.3, 0.3))) for v in r]), r


def run(quick: bool = False) -> list[Measurement]:
    with threadpool_limits(1):
        out: list[Measurement] = []
        sizes = SIZES[:3] if quick else SIZES
        repeat = 20 if quick else 100
        for n in sizes:
            out += _size_rows(n, repeat if n <= 200 else repeat // 4)
        out += _gpy_rows(106, 10 if quick else 40)
        out += _zenoh_rows(106, repeat * 2)
        return out


def _size_rows(n: int, repeat: int) -> list[Measurement]:
    sensor = EdgeSensor(seed=n)
    started = time.perf_counter()
    model = grown_model(n, sensor)
    build_s = time.perf_counter() - started
    taxels, r = _probes(sensor, repeat)
    it = iter(range(10**9))
    samples = time_calls(lambda: model.predict(taxels[next(it) % repeat]), repeat=repeat)
    errors = np.abs([p.r_mm for p in model.predict_batch(taxels)] - r)
    rows = [summarise(SECTION, f"predict n={model.info().n_taps}", samples,
                      note=f"r error mean {errors.mean():.2f} mm, median {np.median(errors):.2f} mm")]
    line = sensor.line(POSITIONS, 0.7, 0.1)
    document = model.to_document()
    adds = max(3, min(10, repeat // 10)) if n <= 200 else 1

    def add() -> None:
        OnlineModel.from_document(document).add_line(line, POSITIONS)

    load = time_calls(lambda: OnlineModel.from_document(document), repeat=adds, warmup=1)
    total = time_calls(add, repeat=adds, warmup=1 if n <= 200 else 0)
    rows.append(summarise(SECTION, f"add_line n={model.info().n_taps}", total - np.median(load),
                          note=f"21 taps; model built in {build_s:.1f} s"))
    return rows


def _gpy_rows(n: int, repeat: int) -> list[Measurement]:
    import GPy

    sensor = EdgeSensor(seed=n)
    model = grown_model(n, sensor)
    state = ModelState.from_document(model.to_document())
    assert state.hyper is not None
    h = state.hyper
    kern = GPy.kern.RBF(2, variance=h.sigma_f**2, lengthscale=[h.l_r, h.l_phi], ARD=True)
    gpy = GPy.models.GPLVM(state.data.y.copy(), 2, X=state.data.x.copy(), kernel=kern)
    gpy.likelihood.variance = state.sigma_n**2 - 1e-8
    taxels, r = _probes(sensor, repeat)
    ours, theirs, t_ours, t_gpy = [], [], [], []
    for y in taxels:
        t0 = time.perf_counter()
        ours.append(model.predict(y).r_mm)
        t1 = time.perf_counter()
        theirs.append(float(np.asarray(gpy.infer_newX(y[None, :], optimize=True)[0])[0, 0]))
        t_ours.append(t1 - t0)
        t_gpy.append(time.perf_counter() - t1)
    base = summarise(SECTION, f"GPy infer_newX n={n}", np.array(t_gpy) * 1e3,
                     note=f"r error mean {np.mean(np.abs(np.array(theirs) - r)):.2f} mm")
    mine = summarise(SECTION, f"predict vs GPy n={n}", np.array(t_ours) * 1e3, baseline=base,
                     note=f"r error mean {np.mean(np.abs(np.array(ours) - r)):.2f} mm")
    return [base, mine]


@contextmanager
def _served(document: bytes) -> Iterator[tuple[str, str]]:
    """A router and a model server in child processes, serving ``document`` as model "bench"."""
    from edgetrace.shared.router import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = tempfile.mkdtemp(prefix="edgetrace-bench-")
    with open(os.path.join(folder, "bench.gplvm"), "wb") as f:
        f.write(document)
    env = {**os.environ, "EDGETRACE_ZENOH_CONNECT": endpoint, "EDGETRACE_MODEL_STORE_DIR": folder,
           "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "EDGETRACE_LOG_LEVEL": "WARNING"}
    router = [sys.executable, "-m", "edgetrace.shared.router", "--listen", endpoint]
    procs = [subprocess.Popen(router, env=env)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "edgetrace.services.model"], env=env))
        yield endpoint, folder
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=10)


def _zenoh_rows(n: int, repeat: int) -> list[Measurement]:
    from edgetrace.services.model.client import ModelClient
    from edgetrace.shared.bus import Bus, BusConfig

    sensor = EdgeSensor(seed=n)
    model = grown_model(n, sensor)
    taxels, _ = _probes(sensor, repeat)
    with _served(model.to_document()) as (endpoint, _), Bus(BusConfig(connect=(endpoint,))) as bus:
        bus.wait_alive(["model"], timeout_s=60.0)
        client = ModelClient(bus, "bench")
        for y in taxels[:5]:
            model.predict(y), client.predict(y)
        local, remote = np.empty(repeat), np.empty(repeat)
        for k, y in enumerate(taxels):  # interleaved, so both see the same machine load
            t0 = time.perf_counter()
            model.predict(y)
            t1 = time.perf_counter()
            client.predict(y)
            local[k], remote[k] = (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3
    base = summarise(SECTION, f"predict in-process n={n}", local)
    over = summarise(SECTION, f"predict through zenoh n={n}", remote, baseline=base,
                     note=f"added {np.median(remote) - np.median(local):.2f} ms median")
    return [base, over]


if __name__ == "__main__":
    from edgetrace.shared.bench import table

    rows = run(quick="--quick" in sys.argv)
    print(table(rows))
    for m in rows:
        if m.note:
            print(f"{m.name}: {m.note}")
