"""flowmot.backends: task order, errors, flags, and pool workers that die with their parent."""

from __future__ import annotations

import operator
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from flowmot.backends import Backend, run_tasks
from flowmot.errors import InputError

REPO = Path(__file__).resolve().parents[2]


def _slow_square(x: int, delay: float) -> int:
    time.sleep(delay)
    return x * x


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three")
    return x


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_back_in_task_order(workers):
    # the first task is the slowest, so a pool finishes it last
    tasks = [(i, 0.3 if i == 0 else 0.0) for i in range(5)]
    seen = []
    out = run_tasks(_slow_square, tasks, Backend("local", workers),
                    on_done=lambda i, r: seen.append((i, r)))
    assert out == [0, 1, 4, 9, 16]
    assert sorted(seen) == [(i, i * i) for i in range(5)]
    if workers == 2:
        assert seen[-1] == (0, 0)  # fed as they finish, not in order


@pytest.mark.parametrize("workers", [1, 2])
def test_a_task_error_reaches_the_caller(workers):
    with pytest.raises(ValueError, match="three"):
        run_tasks(_fail_on_three, [(i,) for i in range(5)], Backend("local", workers))


def test_no_tasks_no_work():
    assert run_tasks(operator.mul, [], Backend("ray", 2)) == []  # Ray not even started


@pytest.mark.parametrize("kwargs, message", [
    ({"name": "dask"}, "--backend must be one of local, ray"),
    ({"workers": 0}, "--workers must be >= 1"),
    ({"address": "auto"}, "--address needs --backend ray"),
])
def test_bad_backend_flags(kwargs, message):
    with pytest.raises(InputError, match=message):
        Backend(**kwargs)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as handle:  # a zombie is dead too
        return handle.read().split(") ")[-1][0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")
def test_pool_workers_die_with_a_killed_parent(tmp_path):
    script = textwrap.dedent(f"""
        import os, sys, time
        sys.path.insert(0, {str(REPO)!r})
        from flowmot.backends import Backend, run_tasks
        def park(path):
            open(path + str(os.getpid()), "w").close()
            time.sleep(120)
        if __name__ == "__main__":
            run_tasks(park, [({str(tmp_path)!r} + "/w",)] * 2, Backend("local", 2))
    """)
    (tmp_path / "parent.py").write_text(script)
    parent = subprocess.Popen([sys.executable, str(tmp_path / "parent.py")], cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("w*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(p.name[1:]) for p in tmp_path.glob("w*")]
        assert len(workers) == 2 and all(_alive(pid) for pid in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers), "orphan pool workers still running"
    finally:
        if parent.poll() is None:
            parent.kill()
