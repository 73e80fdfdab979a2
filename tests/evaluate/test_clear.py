"""CLEAR counts: hand-built cases, and the vectorised core against plain loops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from flowmot.evaluate import ClearEvaluator, FrameData, SequenceData, flatten
from tests.evaluate.builders import cars, frame, sequence
from tests.evaluate.script_reference import reference_id_counts


def counts(spec, iou=0.25):
    data = flatten([sequence(spec)])
    return ClearEvaluator(data, iou).evaluate(np.ones(data.n_tracks, bool))


def one_car(ids):
    """A single ground-truth car over len(ids) frames, tracked by ids[f] (None = missed)."""
    return [
        {"gt": [0], "trk": [] if t is None else [(t, 0.5, 0)]} for t in ids
    ]


def test_gap_is_a_fragmentation_not_a_switch():
    r = counts(one_car([1] * 10 + [None] + [1] * 9))
    assert (r.IDS, r.FRAG, r.FN, r.TP, r.FP) == (0, 1, 1, 19, 0)


def test_switch_across_a_gap_is_not_an_ids():
    r = counts(one_car([1] * 10 + [None] + [2] * 9))
    assert (r.IDS, r.FRAG) == (0, 1)


def test_direct_switch_is_ids_and_frag():
    r = counts(one_car([1] * 10 + [2] * 10))
    assert (r.IDS, r.FRAG) == (1, 1)
    assert r.MOTA == pytest.approx(1 - 1 / 20)


def test_switch_back_and_forth():
    r = counts(one_car([1] * 5 + [2] * 5 + [1] * 5))
    assert (r.IDS, r.FRAG) == (2, 2)


def test_mt_ml():
    spec = [{"gt": [0, 1, 2], "trk": [(1, 0.5, 0)] + ([(2, 0.5, 1)] if f < 5 else [])}
            for f in range(10)]
    r = counts(spec)
    assert (r.MT, r.PT, r.ML, r.n_trajectories) == (1, 1, 1, 3)


def test_unmatched_ignorable_box_is_not_a_false_positive():
    spec = cars(n_cars=1, n_frames=3)
    spec[1]["trk"].append((50, 0.5, None))  # e.g. inside a DontCare region
    spec[1]["ignorable"] = [50]
    spec[2]["trk"].append((51, 0.5, None))  # a plain false positive
    r = counts(spec)
    assert r.FP == 1 and r.TP == 3 and r.MOTA == pytest.approx(1 - 1 / 3)


def test_matched_ignorable_box_is_a_true_positive():
    spec = cars(n_cars=1, n_frames=3)
    spec[0]["ignorable"] = [100]
    r = counts(spec)
    assert (r.TP, r.FP, r.FN) == (3, 0, 0)


def test_ignored_ground_truth_is_neither_tp_nor_fn():
    # gt 1 (truncated) is ignored; matched in frame 0, missed in frame 1.
    spec = [
        {"gt": [0, 1], "trk": [(10, 0.5, 0), (11, 0.5, 1)], "gt_ignored": [1]},
        {"gt": [0, 1], "trk": [(10, 0.5, 0)], "gt_ignored": [1]},
    ]
    r = counts(spec)
    assert r.n_gt == 2 and r.FN == 0 and r.FP == 0 and r.MOTA == 1.0
    # the original counts matches to ignored ground truth as TP (recall, MOTP, sweep)
    assert r.TP == 3 and r.ignored_TP == 1
    assert r.n_trajectories == 1


def test_gate_uses_the_iou_threshold():
    spec = [{"gt": [0], "trk": [(1, 0.5, 0, 0.3)]}]
    assert counts(spec, iou=0.25).TP == 1
    assert counts(spec, iou=0.5).TP == 0 and counts(spec, iou=0.5).FP == 1
    assert counts(spec, iou=0.25).MOTP == pytest.approx(0.3)


def test_hungarian_prefers_more_matches_then_higher_iou():
    # gt0 overlaps t0 (0.9) and t1 (0.6); gt1 overlaps t0 only (0.5): a greedy
    # match would take (gt0, t0) and leave gt1 unmatched.
    sim = [[0.9, 0.6], [0.5, 0.0]]
    f = frame(gt=[0, 1], trk=[(0, 0.5, None), (1, 0.5, None)], sim=sim)
    data = flatten([SequenceData("s", [f])])
    r = ClearEvaluator(data, 0.25).evaluate(np.ones(2, bool))
    assert r.TP == 2 and r.iou_sum == pytest.approx(1.1)


# ---------------------------------------------------------------- references
trajectory = st.lists(
    st.tuples(st.integers(-1, 2), st.sampled_from([False, False, False, True])),
    min_size=1, max_size=12,
)


@settings(max_examples=150, deadline=None)
@given(st.lists(trajectory, min_size=1, max_size=5))
def test_id_counts_match_reference_loop(trajs):
    frames_spec = []
    n_frames = max(len(t) for t in trajs)
    for f in range(n_frames):
        gt, trk, gt_ign = [], [], []
        for k, t in enumerate(trajs):
            if f < len(t):
                tid, ign = t[f]
                gt.append(k)
                if ign:
                    gt_ign.append(k)
                if tid >= 0:
                    trk.append((10 * k + tid, 0.5, k))
        frames_spec.append({"gt": gt, "trk": trk, "gt_ignored": gt_ign})
    r = counts(frames_spec)
    exp_ids = exp_frag = mt = ml = counted = 0
    for k, t in enumerate(trajs):
        g = [10 * k + tid if tid >= 0 else -1 for tid, _ in t]
        ign = [i for _, i in t]
        if all(ign):
            continue
        counted += 1
        if all(x == -1 for x in g):
            ml += 1
            continue
        i, fr, tracked = reference_id_counts(g, ign)
        exp_ids += i
        exp_frag += fr
        ratio = tracked / (len(g) - sum(ign))
        mt += ratio > 0.8
        ml += ratio < 0.2
    assert (r.IDS, r.FRAG, r.MT, r.ML, r.n_trajectories) == (
        exp_ids, exp_frag, mt, ml, counted
    )


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_matching_equals_dense_hungarian(seed):
    rng = np.random.default_rng(seed)
    frames, expected_tp, expected_sum = [], 0, 0.0
    for _ in range(4):
        g, t = rng.integers(0, 5), rng.integers(0, 5)
        sim = rng.uniform(0, 1, (g, t)) * (rng.uniform(0, 1, (g, t)) < 0.4)
        frames.append(FrameData(np.arange(g), np.zeros(g, bool), np.arange(t),
                                np.full(t, 0.5), np.zeros(t, bool), sim))
        cost = np.where(1 - sim <= 0.75, 1 - sim, 1e9)
        if g and t:
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] < 1e9
            expected_tp += int(ok.sum())
            expected_sum += float(sim[rows[ok], cols[ok]].sum())
    data = flatten([SequenceData("s", frames)])
    r = ClearEvaluator(data, 0.25).evaluate(np.ones(data.n_tracks, bool))
    assert r.TP == expected_tp
    assert r.iou_sum == pytest.approx(expected_sum)


def test_duplicate_tracker_id_in_a_frame_is_rejected():
    from flowmot.errors import InputError

    f = frame(gt=[0], trk=[(1, 0.5, 0), (1, 0.5, None)])
    with pytest.raises(InputError, match="appears more than once"):
        flatten([SequenceData("s", [f])])
