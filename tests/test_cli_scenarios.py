"""`simulate --env` and `sweep --env` name the scenarios of the one scenario table
(`envs.scenarios.SCENARIOS`), and reading it waits until a sub-command needs it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from flowmot.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("command", ["simulate", "sweep"])
def test_env_help_lists_the_scenario_table(command, capsys):
    from envs.scenarios import SCENARIOS

    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    listed = re.search(r"--env NAME.*?scenarios?: (.*?) \(default highway\)", text).group(1)
    assert listed.split(", ") == list(SCENARIOS)


def test_sweep_refuses_an_unknown_scenario_in_one_line(tmp_path, capsys):
    assert main(["sweep", "--out", str(tmp_path / "s"), "--env", "highway", "racetrack"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown env 'racetrack'; valid: highway, merge" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_the_cli_parser_reads_no_scenario_table():
    """`import envs` loads highway-env and Embree: `flowmot --help` must not."""
    code = ("import sys; from flowmot.cli import build_parser; build_parser().format_help(); "
            "print(sorted(m for m in ('envs', 'highway_env', 'embreex') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=60)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr
