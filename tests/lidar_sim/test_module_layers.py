"""lidar_sim's modules keep their layers (pyproject's import-linter contract), and a cycle
or an unplaced module breaks the contract.

The breaking test copies the three packages and pyproject.toml to a temporary folder (as
the package-rule tests do), then adds an import that closes a cycle between two lidar_sim
modules (the static-scene cache importing the caster that uses it), and separately a
module the layers do not list.
"""

from __future__ import annotations

import shutil

import pytest

from tests.test_import_rules import PACKAGES, REPO, _lint

pytest.importorskip("importlinter")

CONTRACT = "lidar_sim's modules in layers"


def _verdict(output: str, name: str) -> str:
    """KEPT / BROKEN of the contract whose name starts with ``name`` (names may wrap)."""
    text = " ".join(output.split())
    at = text.find(name)
    assert at >= 0, f"contract {name!r} not reported:\n{output}"
    tail = text[at:]
    kept, broken = tail.find(" KEPT"), tail.find(" BROKEN")
    return "BROKEN" if broken >= 0 and (kept < 0 or broken < kept) else "KEPT"


@pytest.fixture
def copy(tmp_path):
    for package in PACKAGES:
        shutil.copytree(REPO / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pt"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_the_layers_hold_here():
    done = _lint(REPO)
    assert _verdict(done.stdout, CONTRACT) == "KEPT", done.stdout + done.stderr


def test_a_cycle_between_lidar_sim_modules_breaks_the_layers(copy):
    static = copy / "lidar_sim" / "static.py"
    static.write_text(static.read_text() + "\n\ndef _up():\n"
                      "    from lidar_sim.raycast import cast_scan\n    return cast_scan\n")
    done = _lint(copy)
    assert done.returncode != 0
    assert _verdict(done.stdout, CONTRACT) == "BROKEN", done.stdout
    assert _verdict(done.stdout, "lidar_sim is standalone") == "KEPT", done.stdout


def test_a_module_outside_the_layers_breaks_them(copy):
    (copy / "lidar_sim" / "helpers.py").write_text("X = 1\n")
    done = _lint(copy)
    assert _verdict(done.stdout, CONTRACT) == "BROKEN", done.stdout
