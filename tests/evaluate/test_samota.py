"""The recall sweep on hand-built sequences, with values the original script gives.

Scores here are mostly exact in binary (0.5, 0.25, ...), where both protocols
agree; where they are not, the corrected protocol is pinned and the script's
result is checked against the literal re-statement in ``script_reference``.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.evaluate import CORRECTED, SCRIPT, flatten, recall_thresholds, sweep
from tests.evaluate.builders import cars, sequence
from tests.evaluate.script_reference import script_evaluate


def run(spec, iou=0.25, protocol=SCRIPT):
    return sweep(flatten([sequence(spec)]), iou, protocol=protocol)


def assert_script_values(spec, iou=0.25):
    """The script protocol gives what the literal re-statement of the script gives."""
    got, ref = run(spec, iou), script_evaluate([sequence(spec)], iou)
    assert (got.sAMOTA, got.AMOTA, got.AMOTP) == (ref["sAMOTA"], ref["AMOTA"], ref["AMOTP"])
    assert got.thresholds == ref["thresholds"]
    b = ref["best"]
    assert (got.best.TP, got.best.FP, got.best.FN, got.best.IDS) == (
        b["TP"], b["FP"], b["FN"], b["IDS"])
    return got


@pytest.mark.parametrize("score", [0.5, 0.9, 0.1, 1 / 3])
def test_perfect_tracker_scores_one(score):
    # Averaged once, any constant score gives 1. The script re-averages its
    # averages and gives sAMOTA 0.0 for 0.9 (the means drop just under their
    # own threshold) but 1.0 for the others here.
    script = assert_script_values(cars(score=score))
    assert (script.sAMOTA == 1.0) == (score != 0.9)
    if score == 0.9:
        assert script.sAMOTA < 1e-15 and script.best_threshold is None
        assert script.best.MOTA == 1.0  # no pass beats MOTA 0: every track kept
    res = run(cars(score=score), protocol=CORRECTED)
    assert res.sAMOTA == 1.0
    assert res.best.MOTA == 1.0
    assert res.best.IDS == res.best.FRAG == res.best.FP == res.best.FN == 0
    assert res.best.TP == 120
    assert res.AMOTA == 1.0
    assert res.AMOTP == 1.0
    assert len(res.recalls) == 40


def test_reference_identity_switch():
    spec = cars()
    for f in range(15, 30):  # car 0 changes id halfway
        spec[f]["trk"][0] = (200, 0.5, 0)
    res = run(spec)
    assert (res.best.IDS, res.best.FRAG, res.best.FP, res.best.FN) == (1, 1, 0, 0)
    assert res.best.MOTA == pytest.approx(1 - 1 / 120)
    assert round(res.best.MOTA, 4) == 0.9917
    assert res.sAMOTA == pytest.approx((39 + (1 - 1 / 120)) / 40)
    assert round(res.sAMOTA, 4) == 0.9998


def test_reference_one_extra_false_positive():
    spec = cars()
    spec[7]["trk"].append((300, 0.5, None))
    res = run(spec)
    assert (res.best.FP, res.best.IDS, res.best.FN) == (1, 0, 0)
    assert round(res.best.MOTA, 4) == 0.9917
    assert round(res.sAMOTA, 4) == 0.9998


def test_forty_matched_boxes_reach_39_levels():
    res = run(cars(n_cars=4, n_frames=10))
    assert len(res.recalls) == 39
    assert res.sAMOTA == pytest.approx(0.975)


def test_120_matched_boxes_reach_all_levels():
    res = run(cars(n_cars=4, n_frames=30))
    assert res.recalls[-1] == pytest.approx(1.0)
    assert len(res.recalls) == 40


def test_sweep_stops_early_unreached_levels_count_zero():
    # car 0 tracked for 40 frames, car 1 never: recall 0.5 at best -> 20 levels.
    spec = [{"gt": [0, 1], "trk": [(10, 0.7, 0)]} for _ in range(40)]
    assert_script_values(spec)
    res = run(spec, protocol=CORRECTED)
    assert len(res.recalls) == 20
    assert res.recalls[-1] == pytest.approx(0.5)
    assert res.sAMOTA == pytest.approx(0.5)  # 20 levels at sMOTA 1, 20 unreached
    assert res.AMOTA == pytest.approx(20 * 0.5 / 40)
    assert res.best.MOTA == pytest.approx(0.5)


def test_threshold_drops_low_score_tracks():
    # track 1 (0.9) on car A, track 2 (0.3) on car B, track 3 (0.6) a false positive.
    spec = [
        {"gt": [0, 1], "trk": [(1, 0.9, 0), (2, 0.3, 1), (3, 0.6, None)]} for _ in range(20)
    ]
    assert_script_values(spec)
    res = run(spec, protocol=CORRECTED)
    assert res.thresholds == [0.9] * 19 + [0.3] * 20
    assert res.recalls == pytest.approx([k / 40 for k in range(1, 40)])
    high, low = res.per_threshold[0], res.per_threshold[-1]
    assert (high.TP, high.FN, high.FP) == (20, 20, 0)
    assert (low.TP, low.FN, low.FP) == (40, 0, 20)
    expected = (19 + sum(min(1.0, 20 / k) for k in range(20, 40))) / 40
    assert res.sAMOTA == pytest.approx(expected)
    assert res.AMOTA == pytest.approx(39 * 0.5 / 40)
    # both thresholds give MOTA 0.5; the first (highest score) wins
    assert res.best_threshold == 0.9 and res.best.FP == 0


def test_recall_thresholds_walk():
    # N = 80, 40 matched boxes: the k-th box is taken when (k + 0.5) / 80 >= c.
    th, rc = recall_thresholds(np.linspace(1, 0.5, 40), 80)
    assert len(th) == 20
    assert rc == pytest.approx([k / 40 for k in range(1, 21)])
    assert th[-1] == 0.5  # the last box always closes the walk
    assert recall_thresholds(np.array([]), 10) == ([], [])
    # a single match: only the discarded c = 0 entry
    assert recall_thresholds(np.array([0.4]), 10) == ([], [])


def test_no_match_gives_zero():
    spec = [{"gt": [0], "trk": [(1, 0.5, None)]} for _ in range(5)]
    res = run(spec)
    assert res.sAMOTA == 0.0 and res.AMOTA == 0.0
    assert res.best_threshold is None
    assert res.best.FP == 5 and res.best.FN == 5
