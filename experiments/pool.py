"""Run independent experiment jobs in worker processes (spawned: a forked zenoh or PyBullet hangs), and
hand each result back as it finishes. A worker ends itself when the process that started it is gone
(killed, say), instead of tracing on unseen."""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

PARENT_POLL_S = 1.0
"""How often a worker checks that its parent still lives."""


def _end_with(parent: int) -> None:
    """Worker initializer: a daemon thread ends this process once its parent (pid ``parent``) is gone
    (the worker is then re-parented, so its parent pid changes)."""
    def watch() -> None:
        while os.getppid() == parent:
            threading.Event().wait(PARENT_POLL_S)
        os._exit(1)
    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


def run_all(job: Callable[[T], R], work: Sequence[T], jobs: int,
            done: Callable[[R], None] | None = None) -> list[R]:
    """``job`` on every item of ``work`` (in ``jobs`` processes when > 1); results in ``work``'s order."""
    results: dict[int, R] = {}
    if jobs <= 1:
        for i, item in enumerate(work):
            results[i] = job(item)
            if done:
                done(results[i])
        return [results[i] for i in range(len(work))]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_end_with,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(job, item): i for i, item in enumerate(work)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            if done:
                done(results[futures[fut]])
    return [results[i] for i in range(len(work))]
