"""A slow, literal re-statement of AB3DMOT's evaluation passes, for the tests and the benchmark.

Written from the description of ``scripts/KITTI/evaluate.py`` in the reference
notes (§3 and the script's pass order), with its state and arithmetic kept as
it has them, and nothing vectorised:

* every tracker row is an object that lives through all passes; at the start
  of each pass every row's score is replaced by its track's mean over the
  sequence, ``sum / float(len)`` with a plain left-to-right sum (CPython <= 3.11
  ``sum``), of the scores the rows hold *now* (on later passes: earlier means);
* a row's ``valid`` flag is set when it is matched and never reset; an
  unmatched row is ignorable only while it is not valid;
* per frame: full cost matrix ``1 - IoU`` with pairs outside the gate at 1e9,
  the Hungarian method on it, the devkit's counting formulas;
* MOTP sums ``1 - c`` over the matches (c = 1 - IoU);
* pass order: every track (threshold -10000), the recall thresholds, then the
  best one again; the best is the first with MOTA strictly above 0 and above
  all earlier ones.

The only liberty: scipy's Hungarian instead of the ``munkres`` package (they
differ only on exactly tied assignments).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

MAX_COST = 1e9


def plain_sum(values) -> float:
    """CPython <= 3.11 ``sum()`` of floats: 0, then each value added in turn."""
    total = 0
    for v in values:
        total = total + v
    return total


def reference_id_counts(g, ign):
    """The devkit's per-trajectory IDS/FRAG/tracked rules, as a plain loop.

    ``g`` is the matched tracker id per labelled frame (-1 unmatched), ``ign``
    whether that frame's ground truth is ignored.
    """
    ids = frag = 0
    last_id = g[0]
    tracked = 1 if g[0] >= 0 else 0
    f = 0
    for f in range(1, len(g)):
        if ign[f]:
            last_id = -1
            continue
        if last_id != g[f] and last_id != -1 and g[f] != -1 and g[f - 1] != -1:
            ids += 1
        if (f < len(g) - 1 and g[f - 1] != g[f] and last_id != -1 and g[f] != -1
                and g[f + 1] != -1):
            frag += 1
        if g[f] != -1:
            tracked += 1
            last_id = g[f]
    if len(g) > 1 and g[f - 1] != g[f] and last_id != -1 and g[f] != -1 and not ign[f]:
        frag += 1
    return ids, frag, tracked


def sequence_id_counts(traj: dict, ign_traj: dict) -> tuple[int, int]:
    """IDS and FRAG of a sequence's trajectories (fully ignored or never matched: none)."""
    ids = frag = 0
    for gid, gl in traj.items():
        ig = ign_traj[gid]
        if all(ig) or all(x == -1 for x in gl):
            continue
        i, f = reference_id_counts(gl, ig)[:2]
        ids += i
        frag += f
    return ids, frag


class ScriptModel:
    """The script's evaluation object for one class: rows, flags and one pass at a time.

    Args:
        sequences: per-sequence :class:`~flowmot.evaluate.SequenceData`.
        iou: the match gate (``min_overlap``).
        n_frames: frames of every sequence together (FAR's denominator);
            default the frames given.
    """

    def __init__(self, sequences, iou: float, n_frames: int | None = None):
        self.sequences = sequences
        self.min_overlap = iou
        self.n_frames = n_frames if n_frames is not None else sum(len(s.frames) for s in sequences)
        self.rows = [
            [[{"id": int(t), "score": float(sc), "ignorable": bool(ig), "valid": False}
              for t, sc, ig in zip(fr.tracker_ids, fr.tracker_scores, fr.tracker_ignorable,
                                   strict=True)]
             for fr in seq.frames]
            for seq in sequences
        ]

    def compute(self, threshold: float = -10000, recall: float = 1.0) -> dict:
        tp = fp = fn = n_gt = ids = frag = 0
        total_cost = 0
        scores = []
        for seq, seq_rows in zip(self.sequences, self.rows, strict=True):
            per_track: dict[int, list[float]] = {}
            for frame_rows in seq_rows:
                for row in frame_rows:
                    per_track.setdefault(row["id"], []).append(row["score"])
            average, delete = {}, set()
            for tid, values in per_track.items():
                average[tid] = plain_sum(values) / float(len(values))
                if average[tid] < threshold:
                    delete.add(tid)
            for frame_rows in seq_rows:
                for row in frame_rows:
                    row["score"] = average[row["id"]]
            traj: dict[int, list[int]] = {}
            ign_traj: dict[int, list[bool]] = {}
            for fr, frame_rows in zip(seq.frames, seq_rows, strict=True):
                cols = [j for j, row in enumerate(frame_rows) if row["id"] not in delete]
                t = [frame_rows[j] for j in cols]
                g = len(fr.gt_ids)
                for gid in fr.gt_ids:
                    traj.setdefault(int(gid), []).append(-1)
                    ign_traj.setdefault(int(gid), []).append(False)
                matched = [-1] * g
                n_assoc = 0
                if g and t:
                    cost = np.full((g, len(t)), MAX_COST)
                    for r in range(g):
                        for k, j in enumerate(cols):
                            c = 1 - fr.similarity[r, j]
                            if c <= 1 - self.min_overlap:
                                cost[r, k] = c
                    rows, ks = linear_sum_assignment(cost)
                    n_assoc = len(rows)
                    for r, k in zip(rows, ks, strict=True):
                        if cost[r, k] < MAX_COST:
                            matched[r] = k
                            t[k]["valid"] = True
                            total_cost += 1 - cost[r, k]
                            tp += 1
                            scores.append(t[k]["score"])
                            traj[int(fr.gt_ids[r])][-1] = t[k]["id"]
                        else:
                            fn += 1
                n_ignored_trk = sum(1 for row in t if row["ignorable"] and not row["valid"])
                ignored_fn = ignored_tp = 0
                for r in range(g):
                    if fr.gt_ignored[r]:
                        ign_traj[int(fr.gt_ids[r])][-1] = True
                        if matched[r] < 0:
                            ignored_fn += 1
                        else:
                            ignored_tp += 1
                tmp_tp = sum(1 for m in matched if m >= 0) - ignored_tp
                fn += g - n_assoc - ignored_fn
                fp += len(t) - tmp_tp - n_ignored_trk - ignored_tp
                n_gt += g - ignored_fn - ignored_tp
            i, fr_ = sequence_id_counts(traj, ign_traj)
            ids += i
            frag += fr_
        out = dict(TP=tp, FP=fp, FN=fn, IDS=ids, FRAG=frag, n_gt=n_gt, scores=scores)
        out["MOTA"] = 1 - (fn + fp + ids) / float(n_gt) if n_gt else -float("inf")
        out["sMOTA"] = (min(1, max(0, 1 - (fn + fp + ids - (1 - recall) * n_gt)
                                   / float(recall * n_gt))) if n_gt else -float("inf"))
        out["MOTP"] = total_cost / float(tp) if tp else 0
        out["FAR"] = fp / float(self.n_frames)
        out["num_gt"] = tp + fn
        return out


def get_thresholds(scores, num_gt, num_sample_pts=41.0):
    """The script's threshold walk (reference notes §3.5), literally."""
    scores = np.array(scores)
    scores.sort()
    scores = scores[::-1]
    current, thresholds, recalls = 0, [], []
    for i, score in enumerate(scores):
        left = (i + 1) / float(num_gt)
        right = (i + 2) / float(num_gt) if i < len(scores) - 1 else left
        if (right - current) < (current - left) and i < len(scores) - 1:
            continue
        thresholds.append(score)
        recalls.append(current)
        current += 1 / (num_sample_pts - 1.0)
    return thresholds[1:], recalls[1:]


def script_evaluate(sequences, iou: float, n_frames: int | None = None) -> dict:
    """The whole class evaluation, pass by pass as the script runs it."""
    model = ScriptModel(sequences, iou, n_frames)
    first = model.compute()
    thresholds, recalls = get_thresholds(first["scores"], first["num_gt"])
    s_sum = a_sum = p_sum = 0
    best_mota, best_threshold = 0, -10000
    passes = []
    for threshold, recall in zip(thresholds, recalls, strict=True):
        res = model.compute(threshold, recall)
        passes.append(res)
        s_sum += res["sMOTA"]
        a_sum += res["MOTA"]
        p_sum += res["MOTP"]
        if res["MOTA"] > best_mota:
            best_threshold, best_mota = threshold, res["MOTA"]
    best = model.compute(best_threshold)
    return dict(sAMOTA=s_sum / 40.0, AMOTA=a_sum / 40.0, AMOTP=p_sum / 40.0, best=best,
                best_threshold=best_threshold, thresholds=thresholds, recalls=recalls,
                passes=passes)
