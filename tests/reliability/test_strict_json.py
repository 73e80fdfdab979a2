"""Every JSON file we write is strict JSON: no bare NaN/Infinity."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from flowmot.io import atomic_write_json, json_text
from tests.reliability.conftest import run_cli

REPO = Path(__file__).resolve().parents[2]


def strict_load(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity (as any non-Python parser does)."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_text_writes_null_for_non_finite_and_plain_numbers_for_numpy():
    value = {"a": float("nan"), "b": [1.0, float("inf"), -math.inf], "c": np.float32(0.5),
             "d": np.array([[1, 2]]), "e": np.int64(7), "f": (np.nan, "x"), "g": True}
    assert strict_load(json_text(value)) == {"a": None, "b": [1.0, None, None], "c": 0.5,
                                             "d": [[1, 2]], "e": 7, "f": [None, "x"], "g": True}
    assert "NaN" in json.dumps(float("nan"))  # the default this helper exists to avoid


@given(st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=5)
                    | st.floats(allow_nan=True, allow_infinity=True),
                    lambda inner: st.lists(inner, max_size=4)
                    | st.dictionaries(st.text(max_size=3), inner, max_size=4), max_leaves=20))
def test_json_text_is_always_strict_and_keeps_finite_values(value):
    back = strict_load(json_text(value))

    def finite_only(v):
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, list):
            return [finite_only(x) for x in v]
        if isinstance(v, dict):
            return {k: finite_only(x) for k, x in v.items()}
        return v

    assert back == finite_only(value)


def test_atomic_write_json(tmp_path):
    atomic_write_json(tmp_path / "x.json", {"m": float("nan")})
    assert (tmp_path / "x.json").read_text() == '{\n  "m": null\n}\n'


def test_sweep_table_with_an_undefined_metric_is_strict(tmp_path):
    from flowmot.experiments.sweep import write_table

    write_table(tmp_path, [{"env": "highway", "seed": 0, "sAMOTA": float("nan"), "MOTA": 0.5}])
    assert strict_load((tmp_path / "sweep.json").read_text())["cells"] == [
        {"env": "highway", "seed": 0, "sAMOTA": None, "MOTA": 0.5}]


def test_track_and_evaluate_outputs_are_strict(track_root, tmp_path, capsys):
    out = tmp_path / "res"
    assert run_cli(capsys, "track", "--data", track_root, "--out", out, "--quiet",
                   "--flow", "nn", "--no-cache")[0] == 0
    record = strict_load((out / "run.json").read_text())
    assert record["resolved"]["preprocess"]["fov_margin_deg"] > 0
    code, _, err = run_cli(capsys, "evaluate", "--data", track_root, "--results", out,
                           "--json", tmp_path / "m.json", "--no-plot")
    assert code == 0, err
    assert 0 <= strict_load((tmp_path / "m.json").read_text())["Car"]["sAMOTA"] <= 1


def test_no_module_writes_json_around_the_strict_helper():
    """One way to write JSON: flowmot.io.json_text / atomic_write_json."""
    offenders = [str(path.relative_to(REPO)) for path in sorted((REPO / "flowmot").rglob("*.py"))
                 if path.name != "io.py" and re.search(r"\bjson\.dumps?\(", path.read_text())]
    assert offenders == []
