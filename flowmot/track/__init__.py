"""Online 3D multi-object trackers: FlowMOT (scene-flow prediction) and the AB3DMOT baseline.

Both take a :class:`FrameDetections` per frame (LiDAR frame) through
``update(detections, points=..., flow=...)`` and return a
:class:`FrameTracklets`; see ``docs/tracking.md``.
"""

from flowmot.track.ab3dmot import AB3DMOTTracker, correct_orientation
from flowmot.track.association import Assignment, assign, associate
from flowmot.track.flowmot_tracker import FlowMOTTracker
from flowmot.track.oracle import BoxOracleFlow, ego_motion
from flowmot.track.tracklet import FrameDetections, FrameTracklets, TrackerTiming

__all__ = [
    "AB3DMOTTracker",
    "Assignment",
    "BoxOracleFlow",
    "FlowMOTTracker",
    "FrameDetections",
    "FrameTracklets",
    "TrackerTiming",
    "assign",
    "associate",
    "correct_orientation",
    "ego_motion",
    "make_tracker",
]


def make_tracker(name: str, estimator=None, keep_every: int = 1):
    """Tracker by CLI name: ``flowmot``, ``ab3dmot`` or ``ab3dmot-dt`` (told the frame step).

    Args:
        name: tracker name.
        estimator: scene-flow estimator for FlowMOT (ignored by AB3DMOT).
        keep_every: source frames per kept frame; only ``ab3dmot-dt`` uses it (as its
            step when ``update`` is not told ``frame_gap``).
    """
    from flowmot.errors import InputError

    if name == "flowmot":
        return FlowMOTTracker(estimator)
    if name == "ab3dmot":
        return AB3DMOTTracker()
    if name == "ab3dmot-dt":
        return AB3DMOTTracker(frame_dt=float(keep_every), told_frame_gap=True)
    raise InputError(f"unknown tracker {name!r} (choose flowmot, ab3dmot, ab3dmot-dt)")
