"""Online 3D multi-object trackers: FlowMOT (scene-flow prediction) and the AB3DMOT baseline.

Both take a :class:`FrameDetections` per frame (LiDAR frame) through
``update(detections, points=..., flow=..., frame_gap=...)`` and return a
:class:`FrameTracklets`; see ``docs/tracking.md``. :data:`TRACKERS` is the tracker
registry: CLI choices, the pipeline and the studies read it, so adding a tracker is one
new module plus one ``TRACKERS.register`` line here (docs/architecture.md, "How to add").
"""

from flowmot.registry import Registry
from flowmot.track.ab3dmot import AB3DMOTTracker, correct_orientation
from flowmot.track.association import Assignment, assign, associate
from flowmot.track.flowmot_tracker import FlowMOTTracker
from flowmot.track.oracle import BoxOracle, BoxOracleFlow, ego_motion
from flowmot.track.tracklet import FrameDetections, FrameTracklets, TrackerTiming

__all__ = [
    "TRACKERS",
    "AB3DMOTTracker",
    "Assignment",
    "BoxOracle",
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

#: Trackers by name. A factory takes ``keep_every`` (source frames per kept frame) and
#: ``estimator`` (a scene-flow estimator for trackers that estimate flow themselves) and
#: ignores what it does not use. Capabilities: ``uses_flow`` (give it points and scene
#: flow), ``told_frame_gap`` (it uses ``update(..., frame_gap=k)``), ``label`` (its name in
#: tables and legends).
TRACKERS: Registry = Registry("tracker", uses_flow=False, told_frame_gap=False, label="")

TRACKERS.register("flowmot", lambda estimator=None, **_: FlowMOTTracker(estimator),
                  uses_flow=True, label="FlowMOT",
                  summary="FlowMOT: tracklets moved by the scene flow in them")
TRACKERS.register("ab3dmot", lambda **_: AB3DMOTTracker(), label="AB3DMOT",
                  summary="AB3DMOT (2020): 3D Kalman filter, one step per frame")
TRACKERS.register("ab3dmot-dt",
                  lambda keep_every=1, **_: AB3DMOTTracker(frame_dt=float(keep_every),
                                                           told_frame_gap=True),
                  told_frame_gap=True, label="AB3DMOT (told dt)",
                  summary="AB3DMOT told the frame step (not in the original)")


def make_tracker(name: str, estimator=None, keep_every: int = 1):
    """A registered tracker by name (see ``TRACKERS.names()``).

    Args:
        name: tracker name; an unknown one is an InputError listing the valid ones.
        estimator: scene-flow estimator for FlowMOT (ignored by AB3DMOT).
        keep_every: source frames per kept frame; only ``ab3dmot-dt`` uses it (as its
            step when ``update`` is not told ``frame_gap``).
    """
    return TRACKERS.create(name, estimator=estimator, keep_every=keep_every)
