"""detector-stats against fixtures whose statistics are known analytically, a brute-force
matcher, and the real KITTI train labels (label counts and recall of the reference)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from flowmot.boxes import iou3d
from flowmot.detector.reference import REFERENCE
from flowmot.detector.stats import (
    SequenceBoxes,
    lag_pairs,
    match,
    run_lengths,
    statistics,
)

REAL = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
        / "kitti-tracking-train-labels")


def _tracks(n_tracks: int, n_frames: int, rng: np.random.Generator):
    """Cars on parallel lanes 8 m apart (never overlapping), moving forward."""
    frame = np.repeat(np.arange(n_frames), n_tracks)
    track = np.tile(np.arange(n_tracks), n_frames)
    boxes = np.zeros((len(frame), 7))
    x0 = rng.uniform(5, 60, n_tracks)
    boxes[:, 0] = x0[track] + 0.3 * frame
    boxes[:, 1] = 8.0 * (track - n_tracks / 2)
    boxes[:, 2] = -0.9
    boxes[:, 3:6] = (4.0, 1.8, 1.6)
    return frame, track, boxes


def _ar1(n_tracks: int, n_frames: int, phi: float, sigma: float, rng) -> np.ndarray:
    z = np.zeros((n_frames, n_tracks))
    z[0] = rng.normal(size=n_tracks) * sigma
    for f in range(1, n_frames):
        z[f] = phi * z[f - 1] + np.sqrt(1 - phi**2) * sigma * rng.normal(size=n_tracks)
    return z.reshape(-1)  # frame-major, like _tracks


def _analytic_fixture(seed: int = 0):
    """Labels + AR(1) errors of known phi, misses from a known Markov chain, FPs of known
    persistence (two of four FPs of every frame repeat the previous frame's)."""
    rng = np.random.default_rng(seed)
    n_tracks, n_frames = 6, 1500
    frame, track, boxes = _tracks(n_tracks, n_frames, rng)
    det = boxes.copy()
    det[:, 0] += _ar1(n_tracks, n_frames, 0.8, 0.15, rng)
    det[:, 1] += _ar1(n_tracks, n_frames, 0.5, 0.08, rng)
    det[:, 3] += _ar1(n_tracks, n_frames, 0.9, 0.10, rng)
    # miss chain: P(miss | found) = a, P(miss | missed) = q -> stationary a / (1 - q + a)
    a, q = 0.05, 0.6
    missed = np.zeros((n_frames, n_tracks), bool)
    for f in range(1, n_frames):
        p = np.where(missed[f - 1], q, a)
        missed[f] = rng.uniform(size=n_tracks) < p
    keep = ~missed.reshape(-1)
    # FPs far off the lanes: per frame 2 that persist from f - 1 (ids f-1) and 2 new ones
    fp_frames, fp_boxes = [], []
    for f in range(n_frames):
        for k, anchor in enumerate((f - 1, f - 1, f, f)):
            if anchor < 0:
                continue
            fp_frames.append(f)
            fp_boxes.append([100.0 + 10 * (k % 2), 40.0 + 13.0 * (anchor % 7), -0.9,
                             4.0, 1.8, 1.6, 0.0])
    seq = SequenceBoxes(
        n_frames=n_frames, label_frame=frame, label_track=track, label_boxes=boxes,
        occluded=np.zeros(len(frame), np.int64), truncated=np.zeros(len(frame), np.int64),
        det_frame=np.concatenate([frame[keep], fp_frames]),
        det_boxes=np.concatenate([det[keep], np.asarray(fp_boxes)]),
        det_score=np.concatenate([np.full(keep.sum(), 5.0), np.full(len(fp_frames), 1.0)]))
    truth = {"phi": (0.8, 0.5, 0.9), "sigma": (0.15, 0.08), "miss_rate": a / (1 - q + a),
             "run_mean": 1 / (1 - q), "share_ge3": q**2, "n_fp": len(fp_frames)}
    return seq, truth


def test_statistics_recover_known_processes():
    seq, truth = _analytic_fixture()
    s = statistics(match([seq]))
    assert s["recall"] == pytest.approx(1 - truth["miss_rate"], abs=0.01)
    assert s["miss_runs"]["mean"] == pytest.approx(truth["run_mean"], rel=0.08)
    assert s["miss_runs"]["share_ge3"] == pytest.approx(truth["share_ge3"], abs=0.05)
    for key, phi in zip(("dx", "dy", "dl"), truth["phi"], strict=True):
        assert s["lag1"][key] == pytest.approx(phi, abs=0.04)
    assert s["error_std"]["dx"] == pytest.approx(truth["sigma"][0], rel=0.06)
    assert s["error_std"]["dy"] == pytest.approx(truth["sigma"][1], rel=0.06)
    # exact: FPs are far from every label; two of four per frame (f >= 1) repeat f - 1's
    assert s["fp"] == truth["n_fp"]
    assert s["fp_per_frame"] == truth["n_fp"] / seq.n_frames
    assert s["fp_persistence"] == pytest.approx(2 * (seq.n_frames - 1) / (truth["n_fp"] - 2))
    assert s["score_tp"][0] == 5.0 and s["score_fp"][0] == 1.0
    assert s["precision"] == pytest.approx(s["tp"] / (s["tp"] + s["fp"]))


def test_errors_are_detection_minus_label_and_yaw_flips_count_before_the_modulo():
    label = np.array([[10.0, 2.0, -0.9, 4.0, 1.8, 1.6, 0.0]] * 3)
    det = label.copy()
    det[:, 0] += (0.2, -0.1, 0.0)
    det[:, 6] = (0.1, np.pi - 0.05, -0.2)  # the second is a flip: error -0.05 after modulo
    seq = SequenceBoxes(3, np.arange(3), np.zeros(3, np.int64), label, np.zeros(3, np.int64),
                        np.zeros(3, np.int64), np.arange(3), det, np.ones(3))
    s = statistics(match([seq]))
    assert s["tp"] == 3 and s["yaw_flips"] == pytest.approx(1 / 3)
    assert s["error_std"]["dx"] == pytest.approx(np.std([0.2, -0.1, 0.0]))
    assert s["error_std"]["yaw"] == pytest.approx(np.std([0.1, -0.05, -0.2]))


def test_run_lengths_and_lag_pairs_by_hand():
    groups = np.array([0, 0, 0, 0, 1, 1, 1, 2])
    flags = np.array([1, 1, 0, 1, 1, 1, 1, 0], bool)
    assert run_lengths(groups, flags).tolist() == [2, 1, 3]
    seq = np.zeros(5, np.int64)
    i, j = lag_pairs(seq, np.array([1, 1, 1, 2, 2]), np.array([3, 4, 6, 4, 5]), 1)
    assert sorted(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 1), (3, 4)]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_vectorised_matching_equals_per_frame_hungarian(seed):
    rng = np.random.default_rng(seed)
    n_frames, per_frame = 6, 5
    frame = np.repeat(np.arange(n_frames), per_frame)
    labels = np.column_stack([rng.uniform(0, 8, len(frame)), rng.uniform(-3, 3, len(frame)),
                              np.zeros(len(frame)), rng.uniform(2, 4.5, len(frame)),
                              rng.uniform(1, 2, len(frame)), np.full(len(frame), 1.5),
                              rng.uniform(-np.pi, np.pi, len(frame))])
    det_frame = rng.integers(0, n_frames, 40)
    dets = labels[rng.integers(0, len(labels), 40)] + rng.normal(size=(40, 7)) * 0.6
    dets[:, 3:6] = np.abs(dets[:, 3:6]) + 0.3
    seq = SequenceBoxes(n_frames, frame, np.arange(len(frame)), labels,
                        np.zeros(len(frame), np.int64), np.zeros(len(frame), np.int64),
                        det_frame, dets, np.ones(40))
    m = match([seq])
    expected_tp = 0
    for f in range(n_frames):
        iou = iou3d(labels[frame == f], dets[det_frame == f])
        if iou.size:
            r, c = linear_sum_assignment(iou, maximize=True)
            expected_tp += int((iou[r, c] >= 0.25).sum())
    assert int((m.det >= 0).sum()) == expected_tp
    rows, cols = m.tp_pairs()
    assert np.all(m.frame[rows] == m.det_frame[cols])
    np.testing.assert_allclose(m.iou[rows], [iou3d(m.boxes[r:r + 1], m.det_boxes[c:c + 1])[0, 0]
                                             for r, c in zip(rows, cols, strict=True)])


@pytest.mark.skipif(not REAL.is_dir(), reason="shared KITTI labels not present")
@pytest.mark.parametrize("category", ["Car", "Pedestrian", "Cyclist"])
def test_real_labels_with_detections_made_to_match_the_reference(category):
    """Real labels; detections = labels, dropped per range bin to the reference's recall
    (every k-th label of the bin, k from the reference): detector-stats must read back the
    reference's label count and its recall per range bin."""
    from flowmot.detector.data import read_labels, root_sequences
    from flowmot.detector.stateful import range_bin
    from flowmot.detector.stats import SequenceBoxes as SB

    ref = REFERENCE[category]
    seqs = []
    for seq in root_sequences(REAL, "train"):
        sequence, rows = read_labels(REAL, seq)
        lab = rows.of_types(category)
        boxes = lab.boxes_lidar(sequence.calib)
        seqs.append((sequence.n_frames, lab, boxes))
    all_bins = np.concatenate([range_bin(np.hypot(b[:, 0], b[:, 1])) for _, _, b in seqs])
    keep_all = np.zeros(len(all_bins), bool)
    for b, recall in enumerate(ref["recall_by_range"]):
        idx = np.flatnonzero(all_bins == b)
        n_keep = int(round((recall or 0.0) * len(idx)))
        keep_all[idx[np.linspace(0, len(idx) - 1, n_keep).round().astype(int)]] = True
    boxes_in, start = [], 0
    for n_frames, lab, boxes in seqs:
        keep = keep_all[start:start + len(lab)]
        start += len(lab)
        boxes_in.append(SB(n_frames, lab.frame, lab.track_id, boxes, lab.occluded,
                           lab.truncated, lab.frame[keep], boxes[keep], np.ones(keep.sum())))
    s = statistics(match(boxes_in))
    assert s["labels"] == ref["labels"]
    assert s["fp"] == 0 and s["mean_iou"] == 1.0
    for measured, wanted in zip(s["recall_by_range"], ref["recall_by_range"], strict=True):
        if wanted is not None and measured is not None:
            assert measured == pytest.approx(wanted, abs=0.005)
    assert s["recall"] == pytest.approx(ref["recall"], abs=0.01)
