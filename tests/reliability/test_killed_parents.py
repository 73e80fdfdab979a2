"""Killed or interrupted runs: SIGKILL of `simulate --workers 2` leaves no process behind,
a rerun completes the root, and Ctrl-C of `sweep` exits 130 (issue 16, "killed parents")."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def _state_and_ppid(pid: int) -> tuple[str, int] | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (read from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (info := _state_and_ppid(int(entry.name))):
            parents[int(entry.name)] = info[1]
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    info = _state_and_ppid(pid)
    return info is not None and info[0] != "Z"


def _flowmot(*argv) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flowmot", *map(str, argv)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for(condition, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.1)
    return False


def test_sigkill_of_simulate_with_workers_leaves_no_orphans(tmp_path):
    root = tmp_path / "root"
    sim = ["simulate", "--out", root, "--sequences", "2", "--frames", "20", "--lidar",
           "vlp16", "--no-progress"]
    parent = _flowmot(*sim, "--workers", "2")
    try:
        # two pool workers and the Manager up, and the workers simulating into the root
        started = _wait_for(lambda: len(_descendants(parent.pid)) >= 3
                            and len(list((root / ".flowmot" / "partial").glob("*"))) == 2, 120)
        assert started, parent.stderr.read() if parent.poll() is not None else "no workers"
        children = _descendants(parent.pid)
        parent.kill()
        parent.wait()
        gone = _wait_for(lambda: not any(_alive(pid) for pid in children), 10)
        left = [pid for pid in children if _alive(pid)]
    finally:
        for pid in _descendants(parent.pid) if parent.poll() is None else []:
            os.kill(pid, signal.SIGKILL)
    for pid in left:  # do not leak them into the test session either
        os.kill(pid, signal.SIGKILL)
    assert gone, f"processes still running after their parent was killed: {left}"
    assert not (root / ".flowmot" / "complete").exists() or len(
        list((root / ".flowmot" / "complete").iterdir())) < 2
    # a rerun finds no one else writing and completes the root
    rerun = subprocess.run([sys.executable, "-m", "flowmot", *map(str, sim)], cwd=REPO,
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert sorted(p.name for p in (root / ".flowmot" / "complete").iterdir()) == ["0000", "0001"]
    assert len(list((root / "training" / "velodyne" / "0001").glob("*.bin"))) == 20


def test_sigint_during_sweep_exits_130(tmp_path):
    out = tmp_path / "sweep"
    sweep = _flowmot("sweep", "--out", out, "--seeds", "1", "--hz", "10", "--speed-scale", "1",
                     "--tracker", "ab3dmot", "--sequences", "1", "--frames", "40")
    try:
        # interrupt once the sweep's first step (its simulation) is writing
        assert _wait_for(lambda: any((out / "data").glob("*/.flowmot")), 120)
        sweep.send_signal(signal.SIGINT)
        _, err = sweep.communicate(timeout=60)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert sweep.returncode == 130, err
    assert "flowmot sweep: interrupted" in err and "Traceback" not in err, err
