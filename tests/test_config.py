"""flowmot.config: a job's typed config makes its flags, their help and its saved record."""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from flowmot.config import add_arguments, config_fields, field_docs, from_args, given, option
from flowmot.config import record as record_of
from flowmot.experiments.demo import DemoConfig
from flowmot.flag_types import positive_float
from flowmot.flow.train_config import TrainConfig
from flowmot.pipeline import TrackConfig


@dataclass(frozen=True)
class Toy:
    rate: float = field(default=10.0, metadata=option(type=positive_float))
    """frames a second"""
    name: str = "a"
    """a name, 100% plain"""
    out: Path | None = field(default=None, metadata=option(type=Path, default_text="none"))
    """where"""
    cache: bool = field(default=True, metadata=option(negate="--no-cache"))
    """no cache"""
    verbose: bool = False
    """say more"""
    ids: tuple[int, ...] = field(default=(), metadata=option(
        convert=lambda text: tuple(int(t) for t in text.split(","))))
    """ids, comma-separated"""
    hidden: int = field(default=3, metadata=option(cli=False))
    """no flag"""


def _parser(cls) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy", exit_on_error=False)
    add_arguments(parser, cls)
    return parser


def test_field_docstrings_are_read_from_the_source():
    assert field_docs(Toy) == {"rate": "frames a second", "name": "a name, 100% plain",
                               "out": "where", "cache": "no cache", "verbose": "say more",
                               "ids": "ids, comma-separated", "hidden": "no flag"}


def test_flags_parse_into_the_config_and_only_typed_ones_are_given():
    args = _parser(Toy).parse_args(["--rate", "5", "--no-cache", "--ids", "3,1", "--out", "x"])
    assert given(Toy, args) == {"rate": 5.0, "cache": False, "ids": (3, 1), "out": Path("x")}
    assert from_args(Toy, args) == Toy(rate=5.0, cache=False, ids=(3, 1), out=Path("x"))
    assert from_args(Toy, _parser(Toy).parse_args([])) == Toy()
    assert from_args(Toy, _parser(Toy).parse_args(["--verbose"])).verbose is True


def test_help_is_the_docstring_with_the_default():
    text = " ".join(_parser(Toy).format_help().split())
    assert "--rate RATE frames a second (default 10)" in text
    assert "--name NAME a name, 100% plain (default a)" in text
    assert "--out OUT where (default: none)" in text
    assert "--no-cache no cache" in text and "--hidden" not in text


def test_a_bad_value_is_argparses_error_naming_the_flag():
    with pytest.raises(argparse.ArgumentError, match="--rate: must be a finite number > 0"):
        _parser(Toy).parse_args(["--rate", "nan"])


def test_record_is_asdict_made_json_ready():
    record = record_of(Toy(out=Path("p"), ids=(1, 2)))
    assert record == {"rate": 10.0, "name": "a", "out": "p", "cache": True, "verbose": False,
                      "ids": [1, 2], "hidden": 3}
    assert json.loads(json.dumps(record)) == record


@pytest.mark.parametrize("cls", [TrackConfig, TrainConfig, DemoConfig])
def test_every_job_field_has_a_help_text_and_defaults_round_trip(cls):
    docs = field_docs(cls)
    assert {f.name for f in dataclasses.fields(cls)} == set(docs)
    assert all(docs.values())
    assert from_args(cls, _parser(cls).parse_args([])) == cls()
    flags = {f.name for f in config_fields(cls)}
    assert flags <= {f.name for f in dataclasses.fields(cls)} and flags


@pytest.mark.parametrize("module", ["config.py", "flag_types.py"])
def test_the_helper_and_the_flag_types_import_no_flowmot_module(module):
    """They sit below every config that uses them (the pipeline's, the trainer's)."""
    import ast

    tree = ast.parse((Path(__file__).resolve().parents[1] / "flowmot" / module).read_text())
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert imported and not [m for m in imported if m and m.startswith("flowmot")]
