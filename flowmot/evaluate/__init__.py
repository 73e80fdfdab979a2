"""AB3DMOT-compatible KITTI 3D MOT evaluation: sAMOTA, AMOTA, AMOTP, CLEAR counts, HOTA.

Shape (TrackEval's): :mod:`~flowmot.evaluate.kitti_adapter` reads files and
applies KITTI's class and ignore rules; the metric core (:mod:`.clear`,
:mod:`.samota`, :mod:`.hota`) works on plain per-frame arrays
(:class:`FrameData`); :mod:`.report` prints and writes the results. :class:`Protocol` says
whether to follow AB3DMOT's script exactly (the default) or the corrected
variant.
"""

from flowmot.evaluate.clear import ClearEvaluator, ClearResult
from flowmot.evaluate.data import FlatData, FrameData, SequenceData, flatten
from flowmot.evaluate.hota import HotaResult, hota
from flowmot.evaluate.kitti_eval import KittiEvaluation, evaluate_kitti
from flowmot.evaluate.metrics import CategoryResult, evaluate_sequences
from flowmot.evaluate.protocol import CORRECTED, SCRIPT, Protocol
from flowmot.evaluate.samota import NUM_RECALL_STEPS, SweepResult, recall_thresholds, sweep

__all__ = [
    "CORRECTED",
    "NUM_RECALL_STEPS",
    "SCRIPT",
    "ClearEvaluator",
    "CategoryResult",
    "ClearResult",
    "FlatData",
    "FrameData",
    "HotaResult",
    "KittiEvaluation",
    "Protocol",
    "SequenceData",
    "SweepResult",
    "evaluate_kitti",
    "evaluate_sequences",
    "flatten",
    "hota",
    "recall_thresholds",
    "sweep",
]
