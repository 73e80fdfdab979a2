"""Killed or interrupted runs: SIGKILL of `simulate --workers 2` leaves no process behind,
a rerun completes the root, and Ctrl-C of `sweep` exits 130."""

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


def _default_sigint() -> None:
    """A child's Ctrl-C disposition back to the default: started from a shell's background
    job, the test runner inherits SIGINT ignored, and a Python child that inherits it
    ignored keeps it so (no KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _flowmot(*argv) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flowmot", *map(str, argv)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)


def _wait_for(condition, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.1)
    return False


SIM = ["--sequences", "2", "--frames", "20", "--lidar", "vlp16", "--no-progress"]


def _kill_simulate_mid_run(root: Path) -> list[int]:
    """Start `simulate --workers 2`, SIGKILL it while both workers write; returns the pids
    of its processes still alive 10 s later (killed here, so they never leak)."""
    parent = _flowmot("simulate", "--out", root, *SIM, "--workers", "2")
    try:
        # two pool workers up, and both simulating into the root
        started = _wait_for(lambda: len(_descendants(parent.pid)) >= 2
                            and len(list((root / ".flowmot" / "partial").glob("*"))) == 2, 120)
        assert started, parent.stderr.read() if parent.poll() is not None else "no workers"
        children = _descendants(parent.pid)
        parent.kill()
        parent.wait()
        _wait_for(lambda: not any(_alive(pid) for pid in children), 10)
        left = [pid for pid in children if _alive(pid)]
    finally:
        if parent.poll() is None:
            parent.kill()
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    return left


def test_sigkill_of_simulate_with_workers_leaves_no_orphans(tmp_path):
    left = _kill_simulate_mid_run(tmp_path / "root")
    assert left == [], f"processes still running after their parent was killed: {left}"


@pytest.mark.slow
def test_a_rerun_after_sigkill_completes_the_root(tmp_path):
    root = tmp_path / "root"
    assert _kill_simulate_mid_run(root) == []
    complete = root / ".flowmot" / "complete"
    assert not complete.exists() or len(list(complete.iterdir())) < 2
    rerun = subprocess.run([sys.executable, "-m", "flowmot", "simulate", "--out", str(root),
                            *SIM], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert sorted(p.name for p in complete.iterdir()) == ["0000", "0001"]
    assert len(list((root / "training" / "velodyne" / "0001").glob("*.bin"))) == 20


def test_sigint_during_sweep_exits_130(tmp_path):
    out = tmp_path / "sweep"
    # 150 frames: the sweep must still be running when the signal comes, also when a loaded
    # machine wakes this test's poll late (with 40 frames a sweep once finished first)
    sweep = _flowmot("sweep", "--out", out, "--seeds", "1", "--hz", "10", "--speed-scale", "1",
                     "--tracker", "ab3dmot", "--sequences", "1", "--frames", "150")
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
