"""Fixtures for the reliability tests: tiny roots and honestly unwritable places.

A read-only place is a read-only tmpfs mount when running as root (root ignores mode
bits, so ``chmod 555`` would prove nothing) and a ``chmod 555`` folder otherwise. A full
disk is a tiny tmpfs mount (root only). Both skip cleanly where they cannot be made.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from flowmot.cli import main
from flowmot.flow.synthetic import write_dataset
from tests.flow.conftest import TINY_SENSOR
from tests.track.kitti_root import write_root


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``flowmot ARGV`` in-process: (exit status, stdout, stderr)."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    """Exit 2 with a single ``flowmot CMD: error: ...`` line mentioning every needle."""
    lines = [line for line in err.strip().splitlines() if "warning:" not in line]
    assert code == 2, err
    assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _mount_tmpfs(path: Path, options: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True)
    return done.returncode == 0


@contextlib.contextmanager
def _mounted(path: Path, options: str):
    if not _mount_tmpfs(path, options):
        pytest.skip("needs root and tmpfs mounts for this output-place case")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


@pytest.fixture
def readonly_dir(tmp_path):
    """A folder nobody (root included) can write into."""
    place = tmp_path / "readonly"
    if os.geteuid() == 0:
        with _mounted(place, "ro,size=64k"):
            yield place
    else:
        place.mkdir()
        place.chmod(0o555)
        yield place
        place.chmod(0o755)


@pytest.fixture
def full_dir(tmp_path):
    """A writable folder on a file system with only ``FULL_BYTES`` of room."""
    place = tmp_path / "full"
    with _mounted(place, f"size={FULL_BYTES}"):
        yield place


FULL_BYTES = 8192  # two pages: room for a probe file, not for results or checkpoints


def fill(place: Path) -> None:
    """Fill the file system of ``place`` to its last byte."""
    with contextlib.suppress(OSError), open(place / "filler", "wb") as handle:
        while True:
            handle.write(b"\0" * 4096)
            handle.flush()


@pytest.fixture(scope="session")
def track_root(tmp_path_factory):
    """A KITTI-layout root of one 6-frame sequence (val split)."""
    root = tmp_path_factory.mktemp("reliability_kitti")
    write_root(root, {"0000": {"frames": 6}})
    return root


@pytest.fixture(scope="session")
def flow_root(tmp_path_factory):
    """Scene-flow pairs: two sequences of 3 frames (train and val)."""
    root = tmp_path_factory.mktemp("reliability_flow")
    write_dataset(root, n_sequences=2, n_frames=3, seed=3, val_fraction=0.5, cfg=TINY_SENSOR)
    return root


TINY_TRAIN = ["--model", "tiny", "--n-points", "128", "--batch-size", "1", "--val-pairs", "1",
              "--no-progress", "--threads", "1"]
