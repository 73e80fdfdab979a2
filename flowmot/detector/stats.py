"""How a detector errs, measured against labels (``flowmot detector-stats``).

The definitions under which PointRCNN's KITTI statistics were measured (docs/detector.md):
per frame and category, Hungarian assignment on 3D IoU (LiDAR frame), a true positive (TP)
when IoU >= 0.25; recall by range and occlusion; miss runs per track over its labelled
frames; TP errors (detection minus label); lag-1 autocorrelation of dx, dy, dl over
consecutive TP frames of a track; FP persistence (an FP of frame f overlapping, IoU > 0.1,
an FP of frame f-1); FP/frame, precision and scores.

Pure functions on arrays: :func:`match` pairs labels and detections once, :func:`statistics`
summarises, :func:`fit` (in :mod:`.fit`) reads the same :class:`Matches`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from flowmot.boxes import iou3d_pairs, wrap_angle
from flowmot.detector.model import RANGE_EDGES

TP_IOU = 0.25
FP_OVERLAP_IOU = 0.1
ERROR_BINS = ((0.0, 20.0), (20.0, 40.0), (40.0, 80.0))  # dx / dy std per range [m]
MAX_LAG = 10
MIN_TRACK_FRAMES = 10  # tracks shorter than this are left out of the miss-placement shares
NEAR_OBJECT_M = 2.0  # an FP whose BEV centre is this close to a label "shadows" an object
MEMORY_LAGS = (1, 2, 5, 10)  # lags of the radial / lateral error memory


@dataclass(eq=False)
class SequenceBoxes:
    """One category's labels and detections in one sequence (LiDAR frame).

    Attributes:
        n_frames: frames in the sequence (for FP/frame).
        label_frame, label_track: ``(N,)`` int64; label_boxes: ``(N, 7)``;
        occluded, truncated: ``(N,)`` KITTI levels.
        det_frame: ``(K,)`` int64; det_boxes: ``(K, 7)``; det_score: ``(K,)``.
    """

    n_frames: int
    label_frame: np.ndarray
    label_track: np.ndarray
    label_boxes: np.ndarray
    occluded: np.ndarray
    truncated: np.ndarray
    det_frame: np.ndarray
    det_boxes: np.ndarray
    det_score: np.ndarray


@dataclass(eq=False)
class Matches:
    """Labels and detections of many sequences after matching (rows concatenated).

    Label rows: seq, frame, track, boxes, occluded, truncated, det (matched detection row,
    -1 for a miss), iou. Detection rows: det_seq, det_frame, det_boxes, det_score, det_tp,
    fp_prev / fp_next (an FP overlapping an FP of the previous / next frame; False for TPs),
    fp_has_prev (frame f-1 exists). ``n_frames``: total frames.
    """

    seq: np.ndarray
    frame: np.ndarray
    track: np.ndarray
    boxes: np.ndarray
    occluded: np.ndarray
    truncated: np.ndarray
    det: np.ndarray
    iou: np.ndarray
    det_seq: np.ndarray
    det_frame: np.ndarray
    det_boxes: np.ndarray
    det_score: np.ndarray
    det_tp: np.ndarray
    fp_prev: np.ndarray
    fp_next: np.ndarray
    fp_has_prev: np.ndarray
    n_frames: int

    @property
    def range(self) -> np.ndarray:
        """BEV distance of each label's centre from the sensor [m]."""
        return np.hypot(self.boxes[:, 0], self.boxes[:, 1])

    def tp_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(label rows, detection rows) of the true positives."""
        rows = np.flatnonzero(self.det >= 0)
        return rows, self.det[rows]


def frame_pairs(frame_a: np.ndarray, frame_b: np.ndarray, shift: int = 0
                ) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with ``frame_b[j] == frame_a[i] + shift`` (``frame_b`` sorted)."""
    lo = np.searchsorted(frame_b, frame_a + shift, side="left")
    count = np.searchsorted(frame_b, frame_a + shift, side="right") - lo
    i = np.repeat(np.arange(len(frame_a)), count)
    offset = np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count)
    return i, lo[i] + offset


def _assign(lf: np.ndarray, i: np.ndarray, j: np.ndarray, iou: np.ndarray, n_labels: int,
            n_dets: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame Hungarian assignment maximising IoU over the overlapping pairs (i, j);
    frames where no label or detection has two candidates need no solver."""
    keep = iou > 0
    i, j, iou = i[keep], j[keep], iou[keep]
    conflict = ((np.bincount(i, minlength=n_labels)[i] > 1)
                | (np.bincount(j, minlength=n_dets)[j] > 1))
    hard = np.isin(lf[i], np.unique(lf[i[conflict]]))
    det = np.full(n_labels, -1, np.int64)
    best = np.zeros(n_labels)
    det[i[~hard]], best[i[~hard]] = j[~hard], iou[~hard]
    hi, hj, hv = i[hard], j[hard], iou[hard]
    order = np.argsort(lf[hi], kind="stable")
    hi, hj, hv = hi[order], hj[order], hv[order]
    bounds = np.flatnonzero(np.diff(lf[hi])) + 1
    for gi, gj, gv in zip(np.split(hi, bounds), np.split(hj, bounds), np.split(hv, bounds),
                          strict=True):
        if not len(gi):
            continue
        rows, r_idx = np.unique(gi, return_inverse=True)
        cols, c_idx = np.unique(gj, return_inverse=True)
        mat = np.zeros((len(rows), len(cols)))
        mat[r_idx, c_idx] = gv
        r, c = linear_sum_assignment(mat, maximize=True)
        det[rows[r]], best[rows[r]] = cols[c], mat[r, c]
    ok = best >= TP_IOU
    return np.where(ok, det, -1), np.where(ok, best, 0.0)


def _match_sequence(s: SequenceBoxes):
    lo, do = np.argsort(s.label_frame, kind="stable"), np.argsort(s.det_frame, kind="stable")
    lf, lb = s.label_frame[lo], s.label_boxes[lo].reshape(-1, 7)
    df, db = s.det_frame[do], s.det_boxes[do].reshape(-1, 7)
    i, j = frame_pairs(lf, df)
    det, iou = _assign(lf, i, j, iou3d_pairs(lb[i], db[j]), len(lf), len(df))
    tp = np.zeros(len(df), bool)
    tp[det[det >= 0]] = True
    fp_rows = np.flatnonzero(~tp)
    a, b = frame_pairs(df[fp_rows], df[fp_rows], shift=-1)  # FP at f vs FP at f - 1
    linked = iou3d_pairs(db[fp_rows[a]], db[fp_rows[b]]) > FP_OVERLAP_IOU
    fp_prev, fp_next = np.zeros(len(df), bool), np.zeros(len(df), bool)
    fp_prev[fp_rows[a[linked]]] = True
    fp_next[fp_rows[b[linked]]] = True
    has_prev = ~tp & (df >= 1)
    return lo, do, det, iou, tp, fp_prev, fp_next, has_prev


def match(sequences: list[SequenceBoxes]) -> Matches:
    """Match every frame of every sequence (Hungarian on 3D IoU, TP at IoU >= 0.25)."""
    parts, offset = [], 0
    for k, s in enumerate(sequences):
        lo, do, det, iou, tp, fp_prev, fp_next, has_prev = _match_sequence(s)
        parts.append(dict(
            seq=np.full(len(lo), k), frame=s.label_frame[lo], track=s.label_track[lo],
            boxes=s.label_boxes[lo].reshape(-1, 7), occluded=s.occluded[lo],
            truncated=s.truncated[lo], det=np.where(det >= 0, det + offset, -1), iou=iou,
            det_seq=np.full(len(do), k), det_frame=s.det_frame[do],
            det_boxes=s.det_boxes[do].reshape(-1, 7), det_score=s.det_score[do], det_tp=tp,
            fp_prev=fp_prev, fp_next=fp_next, fp_has_prev=has_prev))
        offset += len(do)
    if not parts:
        raise ValueError("no sequences")
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    ints = ("seq", "frame", "track", "occluded", "truncated", "det", "det_seq", "det_frame")
    for key in ints:
        cat[key] = cat[key].astype(np.int64)
    return Matches(**cat, n_frames=int(sum(s.n_frames for s in sequences)))


def run_lengths(groups: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """Lengths of the maximal runs of True in ``flags`` within each group (rows in order)."""
    flags = np.asarray(flags, bool)
    if not len(flags):
        return np.zeros(0, np.int64)
    new_run = np.ones(len(flags), bool)
    new_run[1:] = (groups[1:] != groups[:-1]) | (flags[1:] != flags[:-1])
    starts = np.flatnonzero(new_run)
    lengths = np.diff(np.append(starts, len(flags)))
    return lengths[flags[starts]]


def lag_pairs(seq: np.ndarray, track: np.ndarray, frame: np.ndarray, lag: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of rows of the same track with ``frame[j] == frame[i] + lag``."""
    key = (seq.astype(np.int64) << 42) + ((track.astype(np.int64) + 1) << 21) + frame
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    pos = np.searchsorted(sorted_key, key + lag)
    pos = np.minimum(pos, len(key) - 1)
    hit = sorted_key[pos] == key + lag if len(key) else np.zeros(0, bool)
    return np.flatnonzero(hit), order[pos[hit]]


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def _share(values: np.ndarray, total: int) -> float | None:
    return float(values) / total if total else None


def tp_errors(m: Matches) -> dict[str, np.ndarray]:
    """Per TP (label order): dx, dy, dz, dl, relative dl/dw/dh, yaw error (mod pi), flip,
    radial / lateral centre error, label range, iou, seq, track, frame."""
    rows, dets = m.tp_pairs()
    lab, det = m.boxes[rows], m.det_boxes[dets]
    d = det - lab
    yaw_raw = wrap_angle(d[:, 6])
    rng = np.maximum(np.hypot(lab[:, 0], lab[:, 1]), 1e-6)
    ux, uy = lab[:, 0] / rng, lab[:, 1] / rng
    return {"dx": d[:, 0], "dy": d[:, 1], "dz": d[:, 2], "dl": d[:, 3],
            "rel_size": d[:, 3:6] / lab[:, 3:6],
            "yaw": np.mod(d[:, 6] + np.pi / 2, np.pi) - np.pi / 2,
            "flip": np.abs(yaw_raw) > np.pi / 2,
            "radial": d[:, 0] * ux + d[:, 1] * uy, "lateral": -d[:, 0] * uy + d[:, 1] * ux,
            "range": rng, "iou": m.iou[rows], "seq": m.seq[rows], "track": m.track[rows],
            "frame": m.frame[rows], "score": m.det_score[dets]}


def autocorrelation(e: dict[str, np.ndarray], key: str, lag: int) -> float | None:
    """Pearson correlation of a TP error with the same track's error ``lag`` frames later."""
    i, j = lag_pairs(e["seq"], e["track"], e["frame"], lag)
    return _corr(e[key][i], e[key][j])


def miss_placement(m: Matches) -> dict:
    """Where misses fall in tracks of >= :data:`MIN_TRACK_FRAMES` labelled frames.

    A miss is *head* (before the track's first detection), *tail* (after its last) or
    *mid* (between two); a *mid gap* is a detected frame followed by a missed one inside
    the track, counted per 100 labelled frames. Tracks never detected have neither first
    nor last detection and are left out of the shares (their frames still count).
    """
    order = np.lexsort((m.frame, m.track, m.seq))
    key = m.seq[order] * (1 << 21) + m.track[order]
    found = m.det[order] >= 0
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    lengths = np.diff(np.append(starts, len(key)))
    track_of = np.repeat(np.arange(len(starts)), lengths)
    long_track = (lengths >= MIN_TRACK_FRAMES)[track_of]
    position = np.arange(len(key)) - starts[track_of]
    big = len(key) + 1
    first = np.full(len(starts), big)
    last = np.full(len(starts), -1)
    np.minimum.at(first, track_of[found], position[found])
    np.maximum.at(last, track_of[found], position[found])
    detected = (last >= 0)[track_of]
    miss = ~found & long_track & detected
    head = miss & (position < first[track_of])
    tail = miss & (position > last[track_of])
    mid = miss & ~head & ~tail
    gap = np.zeros(len(key), bool)
    gap[1:] = found[:-1] & ~found[1:] & (track_of[1:] == track_of[:-1])
    gap &= mid
    n_miss, n_frames = int(miss.sum()), int(long_track.sum())
    return {"head": _share(int(head.sum()), n_miss), "mid": _share(int(mid.sum()), n_miss),
            "tail": _share(int(tail.sum()), n_miss),
            "mid_gaps_per_100": 100.0 * gap.sum() / n_frames if n_frames else None,
            "misses": n_miss, "frames": n_frames}


def score_separation(m: Matches) -> dict:
    """Score AUC (probability a TP outscores an FP, ties half) and the share of FPs scoring
    above the TP median."""
    tp, fp = m.det_score[m.det_tp], m.det_score[~m.det_tp]
    if not len(tp) or not len(fp):
        return {"auc": None, "fp_above_tp_median": None}
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate([tp, fp]))
    auc = (ranks[:len(tp)].sum() - len(tp) * (len(tp) + 1) / 2) / (len(tp) * len(fp))
    return {"auc": float(auc), "fp_above_tp_median": float((fp > np.median(tp)).mean())}


def fp_structure(m: Matches) -> dict:
    """FPs near labelled objects (BEV centre within :data:`NEAR_OBJECT_M`) and FP chains:
    an FP linked to an FP of the previous frame it overlaps (IoU > 0.1); a chain is a
    connected set of linked FPs, its length the number of its frames."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    fp = np.flatnonzero(~m.det_tp)
    if not len(fp):
        return {"near_objects": None, "chain_mean": None, "chain_share_ge3": None}
    key = m.det_seq[fp] * (1 << 21) + m.det_frame[fp]
    order = np.argsort(key, kind="stable")
    fp, key = fp[order], key[order]
    label_key = m.seq * (1 << 21) + m.frame
    label_order = np.argsort(label_key, kind="stable")
    i, j = frame_pairs(key, label_key[label_order])
    dist = np.hypot(*(m.det_boxes[fp[i], :2] - m.boxes[label_order[j], :2]).T)
    near = np.zeros(len(fp), bool)
    near[i[dist < NEAR_OBJECT_M]] = True
    a, b = frame_pairs(key, key, shift=-1)
    linked = iou3d_pairs(m.det_boxes[fp[a]], m.det_boxes[fp[b]]) > FP_OVERLAP_IOU
    graph = coo_matrix((np.ones(int(linked.sum())), (a[linked], b[linked])),
                       shape=(len(fp), len(fp)))
    _, component = connected_components(graph, directed=False)
    frames_per_chain = np.bincount(np.unique(np.c_[component, key], axis=0)[:, 0])
    return {"near_objects": float(near.mean()), "chain_mean": float(frames_per_chain.mean()),
            "chain_share_ge3": float((frames_per_chain >= 3).mean())}


def per_track_share(e: dict[str, np.ndarray], values: np.ndarray) -> float | None:
    """Variance of each track's mean error over the total variance (tracks of >= 10 TPs)."""
    key = e["seq"] * (1 << 21) + e["track"]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    keep = counts[inverse] >= MIN_TRACK_FRAMES
    if keep.sum() < 3 or np.var(values[keep]) == 0:
        return None
    means = np.bincount(inverse[keep], values[keep]) / np.maximum(
        np.bincount(inverse[keep]), 1)
    return float(np.var(means[inverse[keep]]) / np.var(values[keep]))


def error_memory(e: dict[str, np.ndarray]) -> dict:
    """Heading / width / height lag-1 autocorrelation, radial / lateral autocorrelation at
    :data:`MEMORY_LAGS`, width at lag 10, and the per-track share of variance."""
    widths = e["rel_size"][:, 1] if len(e["rel_size"]) else np.zeros(0)
    heights = e["rel_size"][:, 2] if len(e["rel_size"]) else np.zeros(0)
    e = {**e, "dw": widths, "dh": heights}
    return {"lag1": {k: autocorrelation(e, k, 1) for k in ("yaw", "dw", "dh")},
            "radial": [autocorrelation(e, "radial", lag) for lag in MEMORY_LAGS],
            "lateral": [autocorrelation(e, "lateral", lag) for lag in MEMORY_LAGS],
            "dw_lag10": autocorrelation(e, "dw", 10),
            "per_track_share": {k: per_track_share(e, v) for k, v in
                                (("radial", e["radial"]), ("lateral", e["lateral"]),
                                 ("dl", e["dl"]), ("dw", widths))}}


def tracking_statistics(m: Matches, e: dict[str, np.ndarray]) -> dict:
    """The statistics that bear on tracking (JSON-ready): miss placement, TP IoU
    quantiles, score separation, FP structure, error memory."""
    iou = e["iou"]
    return {"misses": miss_placement(m),
            "tp_iou": {"p10": float(np.quantile(iou, 0.1)) if len(iou) else None,
                       "median": float(np.median(iou)) if len(iou) else None},
            "scores": score_separation(m), "fp": fp_structure(m), "memory": error_memory(e)}


def statistics(m: Matches) -> dict:
    """The reference statistics of matched labels and detections (JSON-ready)."""
    matched = m.det >= 0
    n_labels, n_tp = len(matched), int(matched.sum())
    n_fp = int((~m.det_tp).sum())
    rng = m.range
    bins = np.clip(np.searchsorted(RANGE_EDGES, rng, side="right") - 1, 0, len(RANGE_EDGES) - 2)
    by_range = [(_share(matched[bins == b].sum(), int((bins == b).sum())), int((bins == b).sum()))
                for b in range(len(RANGE_EDGES) - 1)]
    by_occ = [(_share(matched[m.occluded == o].sum(), int((m.occluded == o).sum())),
               int((m.occluded == o).sum())) for o in range(4)]
    order = np.lexsort((m.frame, m.track, m.seq))
    groups = m.seq[order] * (1 << 21) + m.track[order]
    runs = run_lengths(groups, ~matched[order])
    e = tp_errors(m)
    std = {k: float(np.std(e[k])) if len(e[k]) > 1 else None for k in ("dx", "dy", "yaw")}
    std_by_range = {}
    for lo, hi in ERROR_BINS:
        sel = (e["range"] >= lo) & (e["range"] < hi)
        std_by_range[f"{lo:.0f}-{hi:.0f}"] = {
            "dx": float(np.std(e["dx"][sel])) if sel.sum() > 1 else None,
            "dy": float(np.std(e["dy"][sel])) if sel.sum() > 1 else None, "tp": int(sel.sum())}
    fp = ~m.det_tp
    persistence_base = int(m.fp_has_prev.sum())
    tp_score, fp_score = m.det_score[m.det_tp], m.det_score[fp]
    edges = [f"{a:.0f}-{b:.0f}" if np.isfinite(b) else f">{a:.0f}"
             for a, b in zip(RANGE_EDGES[:-1], RANGE_EDGES[1:], strict=True)]
    return {
        "labels": n_labels, "tp": n_tp, "fp": n_fp, "frames": m.n_frames,
        "recall": _share(n_tp, n_labels),
        "range_bins": edges,
        "recall_by_range": [r for r, _ in by_range],
        "labels_by_range": [n for _, n in by_range],
        "recall_by_occlusion": [r for r, _ in by_occ],
        "labels_by_occlusion": [n for _, n in by_occ],
        "miss_runs": {
            "count": int(len(runs)),
            "mean": float(runs.mean()) if len(runs) else None,
            "median": float(np.median(runs)) if len(runs) else None,
            "share_ge3": float((runs >= 3).mean()) if len(runs) else None,
            "share_ge10": float((runs >= 10).mean()) if len(runs) else None,
            "histogram": np.bincount(runs, minlength=2)[1:].tolist() if len(runs) else [],
        },
        "error_std": std,
        "error_std_by_range": std_by_range,
        "mean_iou": float(e["iou"].mean()) if n_tp else None,
        "share_iou_ge_0.7": float((e["iou"] >= 0.7).mean()) if n_tp else None,
        "yaw_flips": float(e["flip"].mean()) if n_tp else None,
        "lag1": {k: autocorrelation(e, k, 1) for k in ("dx", "dy", "dl")},
        "autocorrelation": {k: [autocorrelation(e, k, lag) for lag in range(1, MAX_LAG + 1)]
                            for k in ("dx", "dy", "dl")},
        "fp_per_frame": n_fp / m.n_frames if m.n_frames else None,
        "precision": _share(n_tp, n_tp + n_fp),
        "fp_persistence": _share(int((fp & m.fp_prev & m.fp_has_prev).sum()), persistence_base),
        "score_tp": [float(tp_score.mean()), float(tp_score.std())] if len(tp_score) else None,
        "score_fp": [float(fp_score.mean()), float(fp_score.std())] if len(fp_score) else None,
        "tracking": tracking_statistics(m, e),
    }
