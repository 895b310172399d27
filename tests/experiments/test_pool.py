"""experiments.pool: jobs in spawned workers, and workers that end once their parent is killed."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from edgetrace.experiments.pool import run_all

SCRIPT = '''
import os, sys, threading
from pathlib import Path
from edgetrace.experiments.pool import run_all

def job(folder: str) -> int:
    Path(folder, f"{os.getpid()}.pid").write_text("")
    threading.Event().wait(600.0)  # a long trace
    return 0

if __name__ == "__main__":
    run_all(job, [sys.argv[1]] * 2, 2)
'''


def _square(x: int) -> int:
    return x * x


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped) counts as gone
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return True


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


def test_results_come_back_in_the_work_order_in_processes_or_not() -> None:
    assert run_all(_square, [3, 1, 2], 2) == run_all(_square, [3, 1, 2], 1) == [9, 1, 4]


def test_workers_end_once_the_process_that_started_them_is_killed(tmp_path: Path) -> None:
    script = tmp_path / "bench.py"
    script.write_text(SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path)], cwd=tmp_path)
    try:
        assert _wait(lambda: len(list(tmp_path.glob("*.pid"))) == 2, 120.0), "the workers never started"
        workers = [int(p.stem) for p in tmp_path.glob("*.pid")]
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=30)
        assert _wait(lambda: not any(_alive(w) for w in workers), 60.0), "a worker outlived its parent"
    finally:
        parent.kill()
        for p in tmp_path.glob("*.pid"):
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(p.stem), signal.SIGKILL)


def test_the_paper_runs_its_jobs_in_the_pool_whose_workers_end_with_their_parent(monkeypatch) -> None:
    from edgetrace.experiments import paper

    calls: list[tuple[object, list[object], int]] = []

    def fake_run_all(job: object, work: list[object], jobs: int, done: object = None) -> list[object]:
        calls.append((job, list(work), jobs))
        return []

    monkeypatch.setattr(paper, "run_all", fake_run_all)
    configs = paper.CONFIGS[:2]
    assert paper.run_online(2, "improved", Path("unused"), jobs=2, configs=configs) == []
    [(job, work, jobs)] = calls
    assert job is paper._run_item and jobs == 2
    assert [(c.label, s) for c, s, _, _ in work] == [(c.label, s) for c in configs for s in range(2)]
