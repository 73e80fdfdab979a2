"""A KITTI-val-sized evaluation end to end (slow: run with -m slow).

Timing lives in ``benchmarks/bench_evaluate.py`` (never a timed assert here);
this checks that the fast path gives, on a set of that size, bit for bit what
the literal pass-by-pass re-statement of AB3DMOT's script gives.
"""

from __future__ import annotations

import pytest

from flowmot.evaluate import evaluate_kitti
from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.synthetic import write_synthetic
from tests.evaluate.script_reference import script_evaluate

VAL_FRAMES = {"0001": 447, "0006": 270, "0008": 390, "0010": 294, "0012": 78, "0013": 340,
              "0014": 106, "0015": 376, "0016": 209, "0018": 339, "0019": 1059}


@pytest.mark.slow
def test_val_sized_set_equals_the_literal_script_loop(tmp_path):
    write_synthetic(tmp_path / "root", tmp_path / "res", VAL_FRAMES, objects_per_frame=13, seed=0)
    run = evaluate_kitti(tmp_path / "root", tmp_path / "res", categories=["all"], progress=False)
    assert [r.status for r in run.results] == ["ok"] * 3
    assert run.results[0].frames == 3908
    loaded = [ka.load_sequence(tmp_path / "root", s, tmp_path / "res") for s in VAL_FRAMES]
    ref = script_evaluate([item.category("Car") for item in loaded], 0.25)
    d = run.results[0].to_dict()
    assert (d["sAMOTA"], d["AMOTA"], d["AMOTP"]) == (ref["sAMOTA"], ref["AMOTA"], ref["AMOTP"])
    assert (d["FP"], d["FN"], d["IDS"], d["FRAG"]) == tuple(
        ref["best"][k] for k in ("FP", "FN", "IDS", "FRAG"))
