"""The recall sweep of AB3DMOT: sAMOTA, AMOTA, AMOTP and the best-MOTA operating point.

1. With every track kept, collect the (mean track) score of every match;
   ``N = TP + FN``.
2. :func:`recall_thresholds` walks those scores in descending order and hands
   out one score threshold per recall target ``k / 40`` (at most one level per
   matched box; the ``c = 0`` entry is discarded; the last box always closes
   the walk). Reproduced as the original does it, for comparability.
3. For each threshold, tracks whose mean score is below it are removed
   entirely and the counts recomputed; ``sMOTA_r`` uses the *target* recall r.
4. ``sAMOTA = sum_k sMOTA_k / 40``, likewise AMOTA and AMOTP; levels never
   reached count as 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowmot.evaluate.clear import ClearEvaluator, ClearResult
from flowmot.evaluate.data import FlatData

NUM_RECALL_STEPS = 40


def recall_thresholds(
    tp_scores: np.ndarray, num_gt: int, steps: int = NUM_RECALL_STEPS
) -> tuple[list[float], list[float]]:
    """Score thresholds and their target recalls, the way AB3DMOT chooses them.

    Walking the scores in descending order with a target ``c`` (start 0, step
    ``1 / steps``), the k-th score (1-based) is taken when ``(k + 0.5) / N >= c``
    -- written, as in the original, as "the next box's recall is not closer to
    ``c`` than this one's" -- and then ``c`` advances; the last score is always
    taken. The first entry (``c = 0``) is dropped.

    Args:
        tp_scores: the score of every matched tracker box, any order.
        num_gt: ``N = TP + FN`` with every track kept.
        steps: number of recall steps (40).

    Returns:
        ``(thresholds, recalls)``, equally long, thresholds non-increasing.
    """
    scores = np.sort(np.asarray(tp_scores, dtype=np.float64))[::-1]
    if len(scores) == 0 or num_gt <= 0:
        return [], []
    step = 1.0 / float(steps)
    current = 0.0
    thresholds: list[float] = []
    recalls: list[float] = []
    last = len(scores) - 1
    for i, score in enumerate(scores.tolist()):
        left = (i + 1) / float(num_gt)
        right = (i + 2) / float(num_gt) if i < last else left
        if (right - current) < (current - left) and i < last:
            continue
        thresholds.append(score)
        recalls.append(current)
        current += step
    return thresholds[1:], recalls[1:]


@dataclass
class SweepResult:
    """Outcome of the sweep for one category and IoU threshold."""

    sAMOTA: float
    AMOTA: float
    AMOTP: float
    best: ClearResult
    best_threshold: float | None
    all_tracks: ClearResult
    thresholds: list[float] = field(default_factory=list)
    recalls: list[float] = field(default_factory=list)
    per_threshold: list[ClearResult] = field(default_factory=list)

    @property
    def curve(self) -> dict[str, list[float]]:
        """Per recall level: target recall, achieved recall, MOTA, sMOTA, MOTP."""
        return {
            "target_recall": list(self.recalls),
            "recall": [r.recall for r in self.per_threshold],
            "MOTA": [r.MOTA for r in self.per_threshold],
            "sMOTA": [r.smota(c) for r, c in zip(self.per_threshold, self.recalls, strict=True)],
            "MOTP": [r.MOTP for r in self.per_threshold],
            "score_threshold": list(self.thresholds),
        }


def sweep(
    data: FlatData,
    iou_threshold: float,
    steps: int = NUM_RECALL_STEPS,
    evaluator: ClearEvaluator | None = None,
) -> SweepResult:
    """Run the full recall sweep (see module doc).

    The best single threshold is the first one of the sweep (highest score
    first) with the highest MOTA; without any match it is "keep every track".
    """
    ev = evaluator or ClearEvaluator(data, iou_threshold)
    keep_all = np.ones(data.n_tracks, bool)
    matched = ev.match(keep_all)
    base = ev.evaluate(keep_all)
    tp_scores = data.track_score[data.trk_track[ev.e_trk[matched]]]
    thresholds, recalls = recall_thresholds(tp_scores, base.TP + base.FN, steps)

    cache: dict[float, ClearResult] = {}
    results: list[ClearResult] = []
    for threshold in thresholds:
        if threshold not in cache:
            cache[threshold] = ev.evaluate(data.track_score >= threshold)
        results.append(cache[threshold])
    samota = sum(r.smota(c) for r, c in zip(results, recalls, strict=True)) / steps
    amota = sum(r.MOTA for r in results) / steps
    amotp = sum(r.MOTP for r in results) / steps
    if results:
        best_index = int(np.argmax([r.MOTA for r in results]))
        best, best_threshold = results[best_index], thresholds[best_index]
    else:
        best, best_threshold = base, None
    return SweepResult(
        sAMOTA=float(samota), AMOTA=float(amota), AMOTP=float(amotp), best=best,
        best_threshold=best_threshold, all_tracks=base, thresholds=thresholds,
        recalls=recalls, per_threshold=results,
    )
