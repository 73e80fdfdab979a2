"""Numeric flags are checked at parse time: non-finite or out of range values stop with one
line naming the flag and its valid range, exit 2."""

from __future__ import annotations

import argparse

import pytest

from flowmot.cli import build_parser
from flowmot.cli.args import BoundedInt, FiniteFloat, finite_float, int_range
from tests.reliability.conftest import assert_one_line_error, run_cli

REQUIRED = {
    "simulate": ["--out", "OUT"],
    "train-flow": ["--data", "D", "--out", "O"],
    "eval-flow": ["--data", "D"],
    "track": ["--data", "D", "--out", "O"],
    "evaluate": ["--data", "D", "--results", "R"],
    "sweep": ["--out", "O"],
    "demo": [],
}

# the cases the campaign found, plus one per flag kind
CASES = [
    ("track", "--hz", "nan", "a finite number > 0"),
    ("track", "--hz", "-5", "a finite number > 0"),
    ("track", "--fov-margin", "nan", ">= 0 and <= 180"),
    ("track", "--fov-margin", "-400", ">= 0 and <= 180"),
    ("train-flow", "--batch-size", "0", "an integer >= 1"),
    ("train-flow", "--n-points", "0", "an integer >= 1"),
    ("train-flow", "--lr", "nan", "a finite number > 0"),
    ("train-flow", "--epochs", "0", "an integer >= 1"),
    ("train-flow", "--lr-gamma", "inf", "> 0 and <= 1"),
    ("eval-flow", "--max-pairs", "-1", "an integer >= 0"),
    ("eval-flow", "--n-points", "zero", "an integer >= 1"),
    ("evaluate", "--iou", "1.5", "> 0 and <= 1"),
    ("evaluate", "--frames-every", "0", "an integer >= 1"),
    ("simulate", "--workers", "0", "an integer >= 1 and <= 256"),
    ("simulate", "--val-fraction", "nan", ">= 0 and <= 1"),
    ("simulate", "--speed-scale", "-inf", "a finite number > 0"),
    ("sweep", "--hz", "nan", "a finite number > 0"),
    ("sweep", "--seeds", "0", "an integer >= 1"),
    ("demo", "--frames", "1", "an integer >= 2"),
]


@pytest.mark.parametrize("command, flag, value, valid", CASES)
def test_bad_numeric_flag_is_one_line_exit_2(command, flag, value, valid, capsys):
    code, out, err = run_cli(capsys, command, *REQUIRED[command], f"{flag}={value}")
    assert_one_line_error(code, err, f"argument {flag}", valid, repr(value))
    assert out == ""


def _flag_actions():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub_parser in sub.choices.items():
        for action in sub_parser._actions:
            if action.option_strings and action.nargs != 0:  # flags taking a value
                yield name, action


def test_every_numeric_flag_of_every_sub_command_is_validated():
    """No sub-command takes a bare ``int``/``float`` flag (NaN or -1 would slip through),
    and every flag with a numeric default goes through a range-checking type."""
    loose = [f"{name} {action.option_strings[0]}" for name, action in _flag_actions()
             if action.type in (int, float)]
    assert loose == []
    numeric = [(name, a) for name, a in _flag_actions()
               if isinstance(a.default, int | float) and not isinstance(a.default, bool)
               or isinstance(a.default, list) and a.default
               and isinstance(a.default[0], int | float)]
    unchecked = [f"{name} {a.option_strings[0]}" for name, a in numeric
                 if not isinstance(a.type, FiniteFloat | BoundedInt)]
    assert numeric and unchecked == []


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e400", "x", ""])
def test_finite_float_refuses_non_finite_text(text):
    with pytest.raises(argparse.ArgumentTypeError, match="must be a finite number"):
        finite_float()(text)


@pytest.mark.parametrize("lo, hi, lo_open, hi_open, value, ok", [
    (0.0, None, True, False, 0.0, False), (0.0, None, False, False, 0.0, True),
    (0.0, 1.0, False, False, 1.0, True), (0.0, 1.0, False, True, 1.0, False),
    (None, None, False, False, -1e300, True), (0.0, 180.0, False, False, 180.0000001, False),
])
def test_finite_float_bounds(lo, hi, lo_open, hi_open, value, ok):
    kind = finite_float(lo, hi, lo_open=lo_open, hi_open=hi_open)
    if ok:
        assert kind(repr(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError):
            kind(repr(value))


@pytest.mark.parametrize("text, ok", [("1", True), ("0", False), ("2.5", False),
                                      ("300", False), ("256", True), ("1e3", False)])
def test_int_range(text, ok):
    kind = int_range(1, 256)
    if ok:
        assert kind(text) == int(text)
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=r"an integer >= 1 and <= 256"):
            kind(text)
