"""The package rules (pyproject's import-linter contracts) hold, and a broken rule fails them.

``lint-imports`` reads ``[tool.importlinter]`` from pyproject.toml in its working folder and
analyses the packages found there first. The second test copies the three packages to a
temporary folder, adds one forbidden import per rule it breaks, and checks that exactly
those contracts are reported broken.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("importlinter")

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("flowmot", "lidar_sim", "envs")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    script = shutil.which("lint-imports")
    command = [script] if script else [
        sys.executable, "-c",
        "import sys; from importlinter.cli import lint_imports_command as c; sys.exit(c())"]
    return subprocess.run([*command, "--no-cache", "--no-logo"], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def _verdicts(output: str) -> dict[str, str]:
    """Contract name -> KEPT / BROKEN from lint-imports' summary (names may wrap a line)."""
    text = " ".join(output.split())
    names = ["lidar_sim is standalone", "trackers import neither kitti",
             "evaluation imports no tracker", "boxes import no kitti",
             "envs import only lidar_sim", "CLI over studies over the pipeline",
             "no import cycle between flowmot's sub-packages"]
    out = {}
    for name in names:
        at = text.find(name)
        assert at >= 0, f"contract {name!r} not reported:\n{output}"
        tail = text[at:]
        kept, broken = tail.find(" KEPT"), tail.find(" BROKEN")
        out[name] = "BROKEN" if broken >= 0 and (kept < 0 or broken < kept) else "KEPT"
    return out


def test_package_rules_hold():
    done = _lint(REPO)
    assert done.returncode == 0, done.stdout + done.stderr
    assert set(_verdicts(done.stdout).values()) == {"KEPT"}


def test_breaking_a_rule_fails(tmp_path):
    for package in PACKAGES:
        shutil.copytree(REPO / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pt"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path).returncode == 0  # the copy itself is clean
    (tmp_path / "flowmot" / "track" / "_bad.py").write_text(
        "def f():\n    from flowmot.kitti import read_velodyne\n    return read_velodyne\n")
    (tmp_path / "lidar_sim" / "_bad.py").write_text("import torch\n")
    (tmp_path / "flowmot" / "kitti" / "_bad.py").write_text("import flowmot.datasets\n")
    done = _lint(tmp_path)
    assert done.returncode != 0
    verdicts = _verdicts(done.stdout)
    broken = {name for name, verdict in verdicts.items() if verdict == "BROKEN"}
    assert broken == {"lidar_sim is standalone", "trackers import neither kitti",
                      "no import cycle between flowmot's sub-packages"}, done.stdout
