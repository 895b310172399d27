"""Benchmark section "sim": one tap with all its frames rendered in-process (target ≤ 15 ms median),
its parts (ray casts + penetration, pin mechanics, rendering), and taps through the sim service over
a real router with every frame received by a subscriber (target ≥ 20 taps/s)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import numpy as np

from edgetrace.shared import keys
from edgetrace.shared.bench import Measurement, summarise, time_calls
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.locations import IMPORT_ROOT
from edgetrace.shared.process import stop_all
from edgetrace.shared.rig_messages import Frame, Pose, TapReply, TapRequest
from edgetrace.shared.router import free_port
from edgetrace.sim.rig import SimRig

SECTION = "sim"


def in_process(quick: bool) -> list[Measurement]:
    """Median ms of a whole tap and of its three stages, on the circle's edge."""
    repeat = 20 if quick else 200
    out = []
    with SimRig("circle", seed=0) as rig:
        pose = Pose(x_mm=-1.0, y_mm=0.0, theta_rad=0.3)
        tap = summarise(
            SECTION,
            f"tap in-process ({rig.settings.frames_per_tap} frames, 320×320)",
            time_calls(lambda: rig.tap(pose), repeat=repeat),
            note="target ≤ 15 ms median",
        )
        out.append(tap)
        heights, each = np.unique(rig.press_profile(rig.settings.depth_mm), return_inverse=True)
        xy = np.array([pose.x_mm, pose.y_mm])
        pen = rig.tactip.penetration(rig.world, xy, pose.theta_rad, heights)
        tips = rig.tactip.pin_tips(pen, 0.0)
        pins = rig.camera.project(tips[each])
        stages = {
            "ray casts + penetration": lambda: rig.tactip.penetration(rig.world, xy, pose.theta_rad, heights),
            f"membrane + pins ({len(heights)} heights)": lambda: rig.tactip.pin_tips(pen, 0.0),
            f"render {len(each)} frames": lambda: rig.camera.render(pins),
        }
        for name, fn in stages.items():
            out.append(summarise(SECTION, name, time_calls(fn, repeat=repeat), baseline=tap))
    return out


def _spawn(args: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, *args], env=env, cwd=IMPORT_ROOT, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def through_service(quick: bool) -> list[Measurement]:
    """Taps through the sim service over a Python router on loopback, every frame received."""
    taps = 30 if quick else 200
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "EDGETRACE_ZENOH_CONNECT": endpoint,
        "EDGETRACE_RIG": "bench",
    }
    procs = [_spawn(["-m", "edgetrace.shared.router", "--listen", endpoint], env)]
    try:
        config = BusConfig(connect=(endpoint,), connect_timeout_s=30.0)
        deadline = time.monotonic() + 30
        while True:
            try:
                bus = Bus(config)
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        with bus:
            procs.append(_spawn(["-m", "edgetrace.sim"], env))
            bus.wait_alive(["sim"], timeout_s=60)
            received = [0]
            lock = threading.Lock()

            def on_frame(_key: str, _msg: Frame) -> None:
                with lock:
                    received[0] += 1

            bus.subscribe(keys.frames("bench"), Frame, on_frame)
            key = keys.arm("bench", "tap")
            for _ in range(5):
                bus.request(key, TapRequest(pose=Pose(x_mm=0.0, y_mm=0.0)), TapReply)
            time.sleep(0.3)
            with lock:
                received[0] = 0
            samples = np.empty(taps)
            expected = 0
            start = time.perf_counter()
            for i in range(taps):
                t0 = time.perf_counter()
                reply = bus.request(
                    key, TapRequest(pose=Pose(x_mm=-0.01 * i, y_mm=0.0)), TapReply, timeout_s=10
                )
                samples[i] = (time.perf_counter() - t0) * 1e3
                expected += reply.frames
            while time.perf_counter() - start < 60:
                with lock:
                    if received[0] >= expected:
                        break
                time.sleep(0.005)
            elapsed = time.perf_counter() - start
            with lock:
                got = received[0]
    finally:
        stop_all(reversed(procs))
    rate = taps / elapsed
    per_tap = summarise(SECTION, "tap through the sim service (request → reply)", samples)
    return [
        per_tap,
        Measurement(
            section=SECTION,
            name="taps/s through the sim service, all frames received",
            median=rate,
            p95=rate,
            unit="taps/s",
            samples=taps,
            note=f"target ≥ 20; frames received {got}/{expected}",
        ),
    ]


def run(quick: bool = False) -> list[Measurement]:
    return in_process(quick) + through_service(quick)
