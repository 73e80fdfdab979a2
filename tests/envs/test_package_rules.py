"""The modules of envs import one another without a cycle, and a cycle fails the rule.

The contract is pyproject's ``acyclic_siblings`` one over ``envs`` (its children are
modules, which the contract treats like sub-packages). ``tests/test_import_rules.py``
checks that every contract holds on the repository; here a copy gets one import back
from the bottom module (``envs.config``) to the scenario table, as a lazy import
inside a function (those count too).
"""

from __future__ import annotations

import shutil

import pytest

from tests.test_import_rules import PACKAGES, REPO, _lint

pytest.importorskip("importlinter")

CONTRACT = "no import cycle between the modules of envs"


def _summary_verdicts(output: str) -> list[str]:
    """``KEPT``/``BROKEN`` of every contract in lint-imports' summary."""
    text = " ".join(output.split())
    return [word for word in text.split() if word in ("KEPT", "BROKEN")]


def test_a_cycle_inside_envs_breaks_only_its_contract(tmp_path):
    for package in PACKAGES:
        shutil.copytree(REPO / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pt"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    config = tmp_path / "envs" / "config.py"
    config.write_text(config.read_text() + (
        "\n\ndef _scenario_names():\n"
        "    from envs.scenarios import SCENARIOS\n"
        "    return list(SCENARIOS)\n"))
    done = _lint(tmp_path)
    assert done.returncode != 0
    text = " ".join(done.stdout.split())
    assert f"{CONTRACT} BROKEN" in text, done.stdout
    assert _summary_verdicts(done.stdout.split("Broken contracts")[0]).count("BROKEN") == 1
    assert ".config -> .scenarios" in done.stdout or ".scenarios -> .config" in done.stdout
