"""Draw docs/figures/tracking_fast_object.png: why FlowMOT's flow-based prediction matters.

A car moving 6 m a frame (a 4 m box: consecutive boxes never overlap) next to
a slow one, perfect detections, exact (oracle) scene flow. Three panels: the
output tracklets of FlowMOT with oracle flow, FlowMOT with zero flow (a
zero-motion prediction), and AB3DMOT (velocity starts at 0).

    PYTHONPATH=. python docs/figures/make_tracking_figure.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flowmot.flow.oracle import BoxOracleFlow
from flowmot.track import AB3DMOTTracker, FlowMOTTracker, FrameDetections
from flowmot.viz import draw_boxes, save_figure, setup_bev_axes

FRAMES = 9


def scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    boxes, clouds = [], []
    for f in range(FRAMES):
        fast = [4.0 + 6.0 * f, -4.0 + 0.4 * f, 0.0, 4.0, 1.8, 1.5, np.arctan2(0.4, 6.0)]
        slow = [15.0 + 0.8 * f, 5.0, 0.0, 4.0, 1.8, 1.5, 0.0]
        b = np.array([fast, slow])
        pts = []
        for box in b:
            local = (rng.random((60, 3)) - 0.5) * box[3:6] * 0.95
            c, s = np.cos(box[6]), np.sin(box[6])
            pts.append(np.c_[box[0] + c * local[:, 0] - s * local[:, 1],
                             box[1] + s * local[:, 0] + c * local[:, 1], local[:, 2]])
        boxes.append(b)
        clouds.append(np.concatenate(pts))
    return boxes, clouds


def run(tracker, boxes, clouds, flow: str):
    out = []
    ids = np.array([1, 2])
    for f in range(FRAMES):
        fl = None
        if f and flow == "oracle":
            fl = BoxOracleFlow(boxes[f - 1], ids, boxes[f], ids).estimate(clouds[f - 1], None)
        elif f and flow == "zero":
            fl = np.zeros((len(clouds[f - 1]), 3))
        out.append(tracker.update(FrameDetections.from_boxes(boxes[f]), points=clouds[f], flow=fl))
    return out


def main() -> None:
    boxes, clouds = scene()
    runs = [("FlowMOT, oracle flow", run(FlowMOTTracker(), boxes, clouds, "oracle")),
            ("FlowMOT, zero flow (no motion)", run(FlowMOTTracker(), boxes, clouds, "zero")),
            ("AB3DMOT (velocity starts at 0)", run(AB3DMOTTracker(), boxes, clouds, "none"))]
    fig, axes = plt.subplots(1, 3, figsize=(12, 6))
    for ax, (title, outputs) in zip(axes, runs, strict=True):
        for f in range(FRAMES):
            draw_boxes(ax, boxes[f], colour="0.75", linestyle="--", label_ids=False)
            draw_boxes(ax, outputs[f].boxes_lidar, outputs[f].track_ids)
        ids = sorted({int(i) for o in outputs for i in o.track_ids})
        setup_bev_axes(ax, x_range=(-2, 58), y_range=(-12, 12),
                       title=f"{title}\noutput ids {ids}")
    fig.suptitle("a 6 m/frame car and a 0.8 m/frame car; grey dashed: ground truth, "
                 "colour: output tracklets by id", fontsize=9)
    path = save_figure(fig, Path(__file__).with_name("tracking_fast_object.png"))
    print(path)


if __name__ == "__main__":
    main()
