"""The recall sweep of AB3DMOT: sAMOTA, AMOTA, AMOTP and the best-MOTA operating point.

1. With every track kept, collect the (mean track) score of every match;
   ``N = TP + FN``. (Which mean, and what carries from pass to pass, is the
   :class:`~flowmot.evaluate.protocol.Protocol`'s choice.)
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
from flowmot.evaluate.protocol import SCRIPT, Protocol
from flowmot.evaluate.script_scores import ScriptScores, sequential_sum

NUM_RECALL_STEPS = 40
SCRIPT_FIRST_THRESHOLD = -10000.0  # the script's first pass keeps tracks scoring at least this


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
    """Outcome of the sweep for one category and IoU threshold.

    ``best_kept`` is the set of tracks behind ``best`` (what HOTA is computed on).
    """

    sAMOTA: float
    AMOTA: float
    AMOTP: float
    best: ClearResult
    best_threshold: float | None
    all_tracks: ClearResult
    thresholds: list[float] = field(default_factory=list)
    recalls: list[float] = field(default_factory=list)
    per_threshold: list[ClearResult] = field(default_factory=list)
    best_kept: np.ndarray | None = None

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


class _PassScores:
    """The track scores of each pass: computed once, or re-averaged as the script does."""

    def __init__(self, data: FlatData, score_average: str):
        self.script = (ScriptScores(data.trk_track, data.trk_score, data.n_tracks)
                       if score_average == "script" else None)
        self.once = data.track_score

    def first(self) -> np.ndarray:
        return self.once if self.script is None else self.script.first()

    def next(self) -> np.ndarray:
        return self.once if self.script is None else self.script.next()


def sweep(
    data: FlatData,
    iou_threshold: float,
    steps: int = NUM_RECALL_STEPS,
    evaluator: ClearEvaluator | None = None,
    protocol: Protocol = SCRIPT,
) -> SweepResult:
    """Run the full recall sweep (see module doc) under ``protocol``.

    Passes run in the script's order: every track (the script's threshold
    -10000 under ``sweep_state="script"``), then each recall level's threshold,
    highest first. With ``score_average="script"`` each pass compares its
    re-averaged track scores (:mod:`.script_scores`); with ``sweep_state=
    "script"`` the matched flags carry over from pass to pass, and the best
    threshold is the first with a MOTA strictly above every earlier one and
    above 0 (none: keep every track), its counts taken from one more pass.
    With ``sweep_state="fresh"`` it is the first threshold with the highest
    MOTA; without any match, "keep every track".
    """
    ev = evaluator or ClearEvaluator(data, iou_threshold)
    stateful = protocol.sweep_state == "script"
    valid = np.zeros(data.n_trk_boxes, bool) if stateful else None
    scores = _PassScores(data, protocol.score_average)
    first = scores.first()
    keep_all = first >= SCRIPT_FIRST_THRESHOLD if stateful else np.ones(data.n_tracks, bool)
    matched = ev.match(keep_all)
    base = ev.evaluate(keep_all, valid)
    tp_scores = first[data.trk_track[ev.e_trk[matched]]]
    thresholds, recalls = recall_thresholds(tp_scores, base.TP + base.FN, steps)

    cacheable = valid is None and scores.script is None
    cache: dict[float, ClearResult] = {}
    results: list[ClearResult] = []
    kept_sets: list[np.ndarray] = []
    for threshold in thresholds:
        kept = scores.next() >= threshold
        if not cacheable:
            results.append(ev.evaluate(kept, valid))
        else:
            if threshold not in cache:
                cache[threshold] = ev.evaluate(kept)
            results.append(cache[threshold])
        kept_sets.append(kept)
    samota = sequential_sum(r.smota(c) for r, c in zip(results, recalls, strict=True)) / steps
    amota = sequential_sum(r.MOTA for r in results) / steps
    amotp = sequential_sum(r.MOTP for r in results) / steps

    best, best_threshold, best_kept = base, None, keep_all
    if stateful:
        best_mota = 0.0
        for r, threshold in zip(results, thresholds, strict=True):
            if r.MOTA > best_mota:
                best_mota, best_threshold = r.MOTA, threshold
        final = SCRIPT_FIRST_THRESHOLD if best_threshold is None else best_threshold
        best_kept = scores.next() >= final
        best = ev.evaluate(best_kept, valid)
    elif results:
        best_index = int(np.argmax([r.MOTA for r in results]))
        best, best_threshold = results[best_index], thresholds[best_index]
        best_kept = kept_sets[best_index]
    return SweepResult(
        sAMOTA=float(samota), AMOTA=float(amota), AMOTP=float(amotp), best=best,
        best_threshold=best_threshold, all_tracks=base, thresholds=thresholds,
        recalls=recalls, per_threshold=results, best_kept=best_kept,
    )
