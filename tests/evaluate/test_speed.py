"""KITTI-val-sized evaluation stays under the 10 s target (slow: run with -m slow)."""

from __future__ import annotations

import time

import pytest

from flowmot.evaluate import evaluate_kitti
from flowmot.evaluate.synthetic import write_synthetic

VAL_FRAMES = {"0001": 447, "0006": 270, "0008": 390, "0010": 294, "0012": 78, "0013": 340,
              "0014": 106, "0015": 376, "0016": 209, "0018": 339, "0019": 1059}


@pytest.mark.slow
def test_val_sized_set_all_classes_under_ten_seconds(tmp_path):
    write_synthetic(tmp_path / "root", tmp_path / "res", VAL_FRAMES, objects_per_frame=13, seed=0)
    start = time.perf_counter()
    run = evaluate_kitti(tmp_path / "root", tmp_path / "res", categories=["all"], progress=False)
    elapsed = time.perf_counter() - start
    assert [r.status for r in run.results] == ["ok"] * 3
    assert run.results[0].frames == 3908
    assert elapsed < 10.0, f"{elapsed:.1f} s"
