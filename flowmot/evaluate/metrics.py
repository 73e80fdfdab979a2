"""One category's full evaluation: sweep, best-MOTA counts, HOTA, and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flowmot.evaluate.clear import ClearEvaluator
from flowmot.evaluate.data import SequenceData, flatten
from flowmot.evaluate.hota import HotaResult, hota
from flowmot.evaluate.protocol import SCRIPT, Protocol
from flowmot.evaluate.samota import SweepResult, sweep

STATUS_OK = "ok"
STATUS_NO_GT = "no ground truth"
STATUS_NO_TRACKS = "no tracker output"


@dataclass
class CategoryResult:
    """Evaluation of one category at one IoU threshold.

    ``status`` is ``"ok"``, ``"no ground truth"`` (nothing to score against:
    every metric is undefined) or ``"no tracker output"`` (the results hold no
    row of this category); ``sweep`` and ``hota`` are None unless ``"ok"``.
    """

    category: str
    iou_threshold: float
    metric: str
    status: str
    frames: int
    n_gt: int
    sweep: SweepResult | None = None
    hota: HotaResult | None = None
    protocol: Protocol = SCRIPT

    def to_dict(self) -> dict[str, Any]:
        """The JSON entry (docs/architecture.md keys first; rates as fractions in [0, 1])."""
        out: dict[str, Any] = {
            "iou_threshold": self.iou_threshold,
            "similarity": "iou3d" if self.metric == "3d" else "iou2d",
            "status": self.status,
            "frames": self.frames,
            "n_gt": self.n_gt,
            "protocol": self.protocol.to_dict(),
        }
        if self.sweep is None:
            return out
        s, b = self.sweep, self.sweep.best
        out.update({
            "sAMOTA": s.sAMOTA, "AMOTA": s.AMOTA, "AMOTP": s.AMOTP,
            "MOTA": b.MOTA, "MOTP": b.MOTP, "IDS": b.IDS, "FRAG": b.FRAG,
            "TP": b.TP, "FP": b.FP, "FN": b.FN,
            "MODA": b.MODA, "precision": b.precision, "recall": b.recall,
            "MT": b.MT_ratio, "ML": b.ML_ratio, "trajectories": b.n_trajectories,
            "FAR": b.FAR, "score_threshold": s.best_threshold,
            "recall_levels": len(s.recalls),
        })
        if self.hota is not None:
            h = self.hota
            out.update({"HOTA": h.HOTA, "DetA": h.DetA, "AssA": h.AssA, "LocA": h.LocA,
                        "DetRe": h.DetRe, "DetPr": h.DetPr, "AssRe": h.AssRe, "AssPr": h.AssPr})
        out["curve"] = s.curve
        return out


def evaluate_sequences(
    sequences: list[SequenceData],
    category: str,
    iou_threshold: float,
    metric: str = "3d",
    with_hota: bool = True,
    has_output: bool = True,
    protocol: Protocol = SCRIPT,
) -> CategoryResult:
    """sAMOTA/AMOTA/AMOTP, the best-MOTA counts and HOTA (at that threshold) of a category.

    Args:
        sequences: the category's per-frame records (from the adapter or by hand).
        category: its name, for the report.
        iou_threshold: match gate (0.25, 0.5, 0.7 in the literature).
        metric: ``"3d"`` or ``"2d"``, for the report only.
        with_hota: also compute HOTA.
        has_output: False when the results hold no row of the category itself
            (only neighbour-class rows, say): reported as "no tracker output".
        protocol: AB3DMOT's script (default) or the corrected variant; only its
            ``score_average`` and ``sweep_state`` act here (the IoU frame and the
            frame set are the adapter's).
    """
    data = flatten(sequences)
    result = CategoryResult(category, float(iou_threshold), metric, STATUS_OK,
                            data.n_frames, data.n_gt, protocol=protocol)
    if data.n_gt == 0:
        result.status = STATUS_NO_GT
        return result
    if data.n_tracks == 0 or not has_output:
        result.status = STATUS_NO_TRACKS
        return result
    evaluator = ClearEvaluator(data, iou_threshold)
    result.sweep = sweep(data, iou_threshold, evaluator=evaluator, protocol=protocol)
    if with_hota:
        result.hota = hota(evaluator, result.sweep.best_kept)
    return result
