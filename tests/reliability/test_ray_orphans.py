"""SIGKILL of a command running a private Ray leaves none of Ray's processes behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
REPO = Path(__file__).resolve().parents[2]

#: a command that runs one minute-long task on a private one-CPU Ray
_RUN = ("import time; from flowmot.backends import Backend, run_tasks; "
        "run_tasks(time.sleep, [(60,)], Backend('ray', 1))")


def _start_time(pid: int) -> int | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else int(fields[19])


def _tree(pid: int) -> dict[int, int]:
    parent_of = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent_of[int(entry.name)] = int(
                    (entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parent_of.items() if p in frontier} - found
        found |= frontier
    return {p: s for p in found if (s := _start_time(p)) is not None}


@pytest.mark.slow  # ~50 s: Ray starts in 10-30 s on a busy machine
def test_sigkill_of_a_ray_command_leaves_no_ray_process():
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    parent = subprocess.Popen([sys.executable, "-c", _RUN], cwd=REPO, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    left: list[int] = []
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:  # Ray up: a raylet with its agents and a task worker
            tree = _tree(parent.pid)
            names = " ".join(Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")
                             for p in tree if Path(f"/proc/{p}/cmdline").exists())
            if "RuntimeEnvAgent" in names and "ray::" in names.replace("ray::RuntimeEnvAgent",
                                                                       "").replace(
                    "ray::DashboardAgent", ""):
                break
            time.sleep(0.5)
        else:
            pytest.fail("Ray did not start within 120 s")
        time.sleep(2)  # the watcher has seen the whole tree
        tree = _tree(parent.pid)
        parent.kill()
        parent.wait()
        end = time.monotonic() + 15
        while time.monotonic() < end and any(_start_time(p) == s for p, s in tree.items()):
            time.sleep(0.5)
        left = [p for p, s in tree.items() if _start_time(p) == s]
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert left == [], f"Ray processes alive 15 s after their command was killed: {left}"
