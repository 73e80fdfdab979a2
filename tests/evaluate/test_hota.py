"""HOTA: analytic cases and the sparse implementation against a dense per-frame loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from flowmot.evaluate import ClearEvaluator, FrameData, SequenceData, flatten, hota
from flowmot.evaluate.hota import ALPHAS
from tests.evaluate.builders import cars, sequence


def run_hota(spec, iou=0.25):
    data = flatten([sequence(spec)])
    return hota(ClearEvaluator(data, iou), np.ones(data.n_tracks, bool))


def test_perfect_tracker():
    r = run_hota(cars())
    assert r.HOTA == pytest.approx(1.0)
    assert r.DetA == pytest.approx(1.0) and r.AssA == pytest.approx(1.0)
    assert r.LocA == pytest.approx(1.0)


def test_localisation_limits_the_alphas():
    spec = [{"gt": [0], "trk": [(1, 0.5, 0, 0.6)]} for _ in range(5)]
    r = run_hota(spec)
    # alpha = 0.05 ... 0.60 reached (12 of 19); LocA 0.6 there, and (TrackEval's
    # guard) 1 where no TP exists
    assert r.HOTA == pytest.approx(12 / 19)
    assert r.LocA == pytest.approx((12 * 0.6 + 7) / 19)


def test_identity_switch_halves_association():
    spec = [{"gt": [0], "trk": [(1 if f < 5 else 2, 0.5, 0)]} for f in range(10)]
    r = run_hota(spec)
    assert r.DetA == pytest.approx(1.0)
    assert r.AssA == pytest.approx(0.5)
    assert r.HOTA == pytest.approx(np.sqrt(0.5))


def test_false_positive_track_and_missed_object():
    spec = [{"gt": [0, 1], "trk": [(1, 0.5, 0), (2, 0.5, None)]} for _ in range(4)]
    r = run_hota(spec)
    assert r.DetA == pytest.approx(4 / (4 + 4 + 4))
    assert r.AssA == pytest.approx(1.0)


def test_ignored_ground_truth_and_its_match_are_removed():
    spec = [{"gt": [0, 1], "trk": [(1, 0.5, 0), (2, 0.5, 1)], "gt_ignored": [1]}
            for _ in range(4)]
    assert run_hota(spec).HOTA == pytest.approx(1.0)


def dense_hota(frames: list[FrameData]) -> float:
    """HOTA with dense per-frame matrices, following the paper step by step."""
    gids = np.unique(np.concatenate([f.gt_ids for f in frames]))
    tids = np.unique(np.concatenate([f.tracker_ids for f in frames]))
    gi = {g: i for i, g in enumerate(gids)}
    ti = {t: i for i, t in enumerate(tids)}
    pot = np.zeros((len(gids), len(tids)))
    gcount, tcount = np.zeros(len(gids)), np.zeros(len(tids))
    for f in frames:
        rows = [gi[g] for g in f.gt_ids]
        cols = [ti[t] for t in f.tracker_ids]
        gcount[rows] += 1
        tcount[cols] += 1
        if len(rows) and len(cols):
            s = f.similarity
            denom = s.sum(0)[None, :] + s.sum(1)[:, None] - s
            norm = np.where(denom > 0, s / np.where(denom > 0, denom, 1), 0)
            pot[np.ix_(rows, cols)] += norm
    align = pot / (gcount[:, None] + tcount[None, :] - pot)
    values = []
    for alpha in ALPHAS:
        tp = fn = fp = 0
        mcount = np.zeros_like(pot)
        for f in frames:
            rows = [gi[g] for g in f.gt_ids]
            cols = [ti[t] for t in f.tracker_ids]
            n_tp = 0
            if len(rows) and len(cols):
                score = align[np.ix_(rows, cols)] * f.similarity
                r, c = linear_sum_assignment(-score)
                ok = f.similarity[r, c] >= alpha - np.finfo(float).eps
                for a, b in zip(r[ok], c[ok], strict=True):
                    mcount[rows[a], cols[b]] += 1
                n_tp = int(ok.sum())
            tp += n_tp
            fn += len(rows) - n_tp
            fp += len(cols) - n_tp
        ass = mcount / np.maximum(1, gcount[:, None] + tcount[None, :] - mcount)
        assa = (mcount * ass).sum() / max(1, tp)
        deta = tp / max(1, tp + fn + fp)
        values.append(np.sqrt(deta * assa))
    return float(np.mean(values))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_sparse_hota_equals_dense_loop(seed):
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(int(rng.integers(1, 7))):
        g = rng.choice(4, size=int(rng.integers(0, 4)), replace=False)
        t = rng.choice(5, size=int(rng.integers(0, 5)), replace=False)
        # distinct similarities (ties make the Hungarian choice arbitrary)
        sim = rng.uniform(0.01, 1, (len(g), len(t))) * (rng.uniform(0, 1, (len(g), len(t))) < 0.6)
        frames.append(FrameData(g, np.zeros(len(g), bool), t, np.full(len(t), 0.5),
                                np.zeros(len(t), bool), sim))
    if not any(len(f.gt_ids) for f in frames) or not any(len(f.tracker_ids) for f in frames):
        return
    data = flatten([SequenceData("s", frames)])
    # no ignore rule applies here, so the CLEAR gate does not matter
    got = hota(ClearEvaluator(data, 0.5), np.ones(data.n_tracks, bool)).HOTA
    assert got == pytest.approx(dense_hota(frames), abs=1e-12)
