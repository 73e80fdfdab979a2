"""Online 3D multi-object trackers: FlowMOT (scene-flow prediction) and the AB3DMOT baseline.

Both take a :class:`FrameDetections` per frame (LiDAR frame) through
``update(detections, points=..., flow=..., frame_gap=...)`` and return a
:class:`FrameTracklets`; see ``docs/tracking.md``. :data:`TRACKERS` is the tracker
registry: CLI choices, the pipeline and the studies read it, so adding a tracker is one
new module plus one ``TRACKERS.register`` line here (docs/architecture.md, "How to add").
"""

from __future__ import annotations

import importlib
from typing import Any

from flowmot.registry import Registry

#: Public names -> the module defining them, imported on first use (PEP 562), so that
#: reading the registry (``flowmot --help``'s choices) imports no numpy or scipy.
_LAZY = {
    "AB3DMOTTracker": "ab3dmot", "correct_orientation": "ab3dmot",
    "Assignment": "association", "assign": "association", "associate": "association",
    "FlowMOTTracker": "flowmot_tracker",
    "FrameDetections": "tracklet", "FrameTracklets": "tracklet", "TrackerTiming": "tracklet",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"flowmot.track.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'flowmot.track' has no attribute {name!r}")


__all__ = [
    "TRACKERS",
    "AB3DMOTTracker",
    "Assignment",
    "FlowMOTTracker",
    "FrameDetections",
    "FrameTracklets",
    "TrackerTiming",
    "assign",
    "associate",
    "correct_orientation",
    "make_tracker",
]

#: Trackers by name. A factory takes ``keep_every`` (source frames per kept frame) and
#: ignores it if unused; trackers get scene flow passed in (``update(..., flow=)``), never
#: an estimator of their own, and those with ``uses_flow`` count ``flow_predictions`` and
#: ``fallback_predictions`` (tracklets predicted from flow / by the fallback).
#: Capabilities: ``uses_flow`` (give it points and scene flow), ``told_frame_gap`` (it uses
#: ``update(..., frame_gap=k)``), ``reads_flow_in_boxes`` (its ``flow_boxes()`` names the
#: previous frame's boxes whose points' flow its next update reads, so the online loop asks
#: the flow source for those rows only), ``label`` (its name in tables and legends).
TRACKERS: Registry = Registry("tracker", uses_flow=False, told_frame_gap=False,
                              reads_flow_in_boxes=False, label="")

def _flowmot(**_: Any):
    from flowmot.track.flowmot_tracker import FlowMOTTracker

    return FlowMOTTracker()


def _ab3dmot(**_: Any):
    from flowmot.track.ab3dmot import AB3DMOTTracker

    return AB3DMOTTracker()


def _ab3dmot_dt(keep_every: int = 1, **_: Any):
    from flowmot.track.ab3dmot import AB3DMOTTracker

    return AB3DMOTTracker(frame_dt=float(keep_every), told_frame_gap=True)


TRACKERS.register("flowmot", _flowmot, uses_flow=True, reads_flow_in_boxes=True,
                  label="FlowMOT", summary="FlowMOT: tracklets moved by the scene flow in them")
TRACKERS.register("ab3dmot", _ab3dmot, label="AB3DMOT",
                  summary="AB3DMOT (2020): 3D Kalman filter, one step per frame")
TRACKERS.register("ab3dmot-dt", _ab3dmot_dt, told_frame_gap=True, label="AB3DMOT (told dt)",
                  summary="AB3DMOT told the frame step (not in the original)")


def make_tracker(name: str, keep_every: int = 1):
    """A registered tracker by name (see ``TRACKERS.names()``).

    Args:
        name: tracker name; an unknown one is an InputError listing the valid ones.
        keep_every: source frames per kept frame; only ``ab3dmot-dt`` uses it (as its
            step when ``update`` is not told ``frame_gap``).
    """
    return TRACKERS.create(name, keep_every=keep_every)
