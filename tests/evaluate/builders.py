"""Hand-built sequences for the metric-core tests."""

from __future__ import annotations

import numpy as np

from flowmot.evaluate import FrameData, SequenceData


def frame(gt=(), trk=(), gt_ignored=None, ignorable=None, sim=None) -> FrameData:
    """One frame from a compact description.

    Args:
        gt: ground-truth ids.
        trk: tuples ``(tracker_id, score, gt_id_or_None[, iou])``; a tracker box
            overlaps only the ground truth it names, with ``iou`` (default 1).
        gt_ignored: ids of ignored ground truth.
        ignorable: tracker ids that are ignorable when unmatched.
        sim: optional full similarity matrix overriding the above.
    """
    gt = list(gt)
    gt_ign = set(gt_ignored or ())
    ign = set(ignorable or ())
    s = np.zeros((len(gt), len(trk)))
    for j, t in enumerate(trk):
        if t[2] is not None:
            s[gt.index(t[2]), j] = t[3] if len(t) > 3 else 1.0
    if sim is not None:
        s = np.asarray(sim, dtype=float)
    return FrameData(
        gt_ids=np.array(gt, dtype=np.int64),
        gt_ignored=np.array([g in gt_ign for g in gt], dtype=bool),
        tracker_ids=np.array([t[0] for t in trk], dtype=np.int64),
        tracker_scores=np.array([t[1] for t in trk], dtype=float),
        tracker_ignorable=np.array([t[0] in ign for t in trk], dtype=bool),
        similarity=s,
    )


def cars(n_cars: int = 4, n_frames: int = 30, score: float = 0.5) -> list[dict]:
    """Per-frame mutable description of a perfect tracker: car i tracked by id 100 + i."""
    return [
        {"gt": list(range(n_cars)), "trk": [(100 + i, score, i) for i in range(n_cars)]}
        for _ in range(n_frames)
    ]


def sequence(spec: list[dict], name: str = "0000") -> SequenceData:
    return SequenceData(name=name, frames=[frame(**f) for f in spec])
