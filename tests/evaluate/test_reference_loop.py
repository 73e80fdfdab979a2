"""The fast core (corrected protocol) against a plain, frame-by-frame re-statement of the devkit.

Pinned to ``CORRECTED`` (each track's mean once, every pass fresh): the
script's own arithmetic is checked against ``script_reference`` in
``test_script_protocol.py``.

The reference below follows the written description (reference notes §3) as
literally as possible: for every pass it rebuilds each frame's full cost
matrix (forbidden pairs at 1e9), runs the Hungarian method on it, counts with
the devkit's formulas, collects each trajectory's matched ids and walks them.
No component splitting, caching or vectorisation.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from flowmot.evaluate import CORRECTED, FrameData, SequenceData, flatten, sweep
from tests.evaluate.script_reference import sequence_id_counts


def reference_pass(sequences, track_mean, threshold, iou):
    tp = fp = fn = n_gt = ids = frag = 0
    iou_sum = 0.0
    for s, seq in enumerate(sequences):
        traj: dict[int, list[int]] = {}
        ign_traj: dict[int, list[bool]] = {}
        for fr in seq.frames:
            keep = np.array([track_mean[(s, t)] >= threshold for t in fr.tracker_ids], bool)
            keep = keep.reshape(-1)
            t_ids = fr.tracker_ids[keep]
            t_ign = fr.tracker_ignorable[keep]
            sim = fr.similarity[:, keep]
            g, t = sim.shape
            matched_trk = np.full(g, -1)
            if g and t:
                cost = np.where(1 - sim <= 1 - iou, 1 - sim, 1e9)
                rows, cols = linear_sum_assignment(cost)
                for r, c in zip(rows, cols, strict=True):
                    if cost[r, c] < 1e9:
                        matched_trk[r] = c
            valid = np.zeros(t, bool)
            valid[matched_trk[matched_trk >= 0]] = True
            n_match = int((matched_trk >= 0).sum())
            ignored_trackers = int((t_ign & ~valid).sum())
            ignored_fn = int(((matched_trk < 0) & fr.gt_ignored).sum())
            ignored_tp = int(((matched_trk >= 0) & fr.gt_ignored).sum())
            tp += n_match
            fn += int((matched_trk < 0).sum()) - ignored_fn
            fp += t - (n_match - ignored_tp) - ignored_trackers - ignored_tp
            n_gt += g - ignored_fn - ignored_tp
            iou_sum += sum(sim[r, c] for r, c in enumerate(matched_trk) if c >= 0)
            for r, gid in enumerate(fr.gt_ids):
                traj.setdefault(int(gid), []).append(
                    int(t_ids[matched_trk[r]]) if matched_trk[r] >= 0 else -1)
                ign_traj.setdefault(int(gid), []).append(bool(fr.gt_ignored[r]))
        i, fr_ = sequence_id_counts(traj, ign_traj)
        ids += i
        frag += fr_
    mota = 1 - (fn + fp + ids) / n_gt
    motp = iou_sum / tp if tp else 0.0
    return dict(TP=tp, FP=fp, FN=fn, IDS=ids, FRAG=frag, n_gt=n_gt, MOTA=mota, MOTP=motp)


def reference_sweep(sequences, iou):
    track_mean = {}
    for s, seq in enumerate(sequences):
        per: dict[int, list[float]] = {}
        for fr in seq.frames:
            for t, sc in zip(fr.tracker_ids, fr.tracker_scores, strict=True):
                per.setdefault(int(t), []).append(float(sc))
        for t, v in per.items():
            track_mean[(s, t)] = v[0] + sum(x - v[0] for x in v) / len(v)
    # TP scores of the pass that keeps everything, N = TP + FN
    scores, n = [], 0
    for s, seq in enumerate(sequences):
        for fr in seq.frames:
            g, t = fr.similarity.shape
            if g and t:
                cost = np.where(1 - fr.similarity <= 1 - iou, 1 - fr.similarity, 1e9)
                rows, cols = linear_sum_assignment(cost)
                for r, c in zip(rows, cols, strict=True):
                    if cost[r, c] < 1e9:
                        scores.append(track_mean[(s, int(fr.tracker_ids[c]))])
    base = reference_pass(sequences, track_mean, -np.inf, iou)
    n = base["TP"] + base["FN"]
    scores = sorted(scores, reverse=True)
    picked, c = [], 0.0
    for k, sc in enumerate(scores, start=1):
        # take the k-th score when (k + 0.5) / N >= c, written as the original compares
        # (exact ties at (k + 0.5) / N == c are decided by its round-off)
        nearer_next = ((k + 1) / n - c) < (c - k / n)
        if not nearer_next or k == len(scores):
            picked.append((sc, c))
            c += 1 / 40
    picked = picked[1:]
    samota = amota = amotp = 0.0
    best = None
    for sc, r in picked:
        res = reference_pass(sequences, track_mean, sc, iou)
        sm = 1 - (res["IDS"] + res["FP"] + res["FN"] - (1 - r) * res["n_gt"]) / (r * res["n_gt"])
        samota += min(1.0, max(0.0, sm)) / 40
        amota += res["MOTA"] / 40
        amotp += res["MOTP"] / 40
        if best is None or res["MOTA"] > best["MOTA"]:
            best = res
    return samota, amota, amotp, best


def random_sequences(seed: int) -> list[SequenceData]:
    rng = np.random.default_rng(seed)
    seqs = []
    for s in range(int(rng.integers(1, 3))):
        track_score = rng.uniform(0, 1, 12)
        frames = []
        for _ in range(int(rng.integers(3, 15))):
            g = rng.choice(6, size=int(rng.integers(0, 5)), replace=False)
            t = rng.choice(12, size=int(rng.integers(0, 6)), replace=False)
            sim = rng.uniform(0.05, 1, (len(g), len(t)))
            sim *= rng.uniform(0, 1, sim.shape) < 0.45
            frames.append(FrameData(
                gt_ids=g, gt_ignored=rng.uniform(0, 1, len(g)) < 0.15, tracker_ids=t,
                tracker_scores=track_score[t] + rng.normal(0, 0.01, len(t)),
                tracker_ignorable=rng.uniform(0, 1, len(t)) < 0.2, similarity=sim))
        seqs.append(SequenceData(f"{s:04d}", frames))
    return seqs


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.25, 0.5, 0.7]))
def test_core_equals_reference_loop(seed, iou):
    seqs = random_sequences(seed)
    data = flatten(seqs)
    if data.n_gt == 0:
        return
    got = sweep(data, iou, protocol=CORRECTED)
    samota, amota, amotp, best = reference_sweep(seqs, iou)
    assert got.sAMOTA == pytest.approx(samota, abs=1e-12)
    assert got.AMOTA == pytest.approx(amota, abs=1e-12)
    assert got.AMOTP == pytest.approx(amotp, abs=1e-12)
    if best is not None:
        b = got.best
        assert (b.TP, b.FP, b.FN, b.IDS, b.FRAG, b.n_gt) == tuple(
            best[k] for k in ("TP", "FP", "FN", "IDS", "FRAG", "n_gt"))
        assert b.MOTP == pytest.approx(best["MOTP"], abs=1e-12)
