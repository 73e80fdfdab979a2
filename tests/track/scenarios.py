"""Synthetic tracking scenarios with exact ground truth, for the tracker tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowmot.flow.oracle import BoxOracleFlow
from flowmot.track import FrameDetections


@dataclass
class Scenario:
    boxes: list[np.ndarray]  # per frame (K, 7), LiDAR frame
    ids: list[np.ndarray]  # per frame (K,) ground-truth ids
    points: list[np.ndarray]  # per frame (P, 3) object + background points


def moving_objects(
    n_frames: int,
    starts: list[tuple[float, float, float]],  # (x, y, yaw)
    speeds: list[float],  # [m/frame]
    yaw_rates: list[float] | None = None,  # [rad/frame]
    size: tuple[float, float, float] = (4.0, 1.8, 1.5),
    points_per_box: int = 60,
    background: int = 200,
    seed: int = 0,
) -> Scenario:
    """Objects under a unicycle model (constant speed and turn rate), static sensor."""
    rng = np.random.default_rng(seed)
    yaw_rates = yaw_rates or [0.0] * len(starts)
    state = np.array(starts, dtype=np.float64)
    bg = np.c_[rng.uniform(-40, 80, (background, 2)), rng.uniform(0.2, 3, background)]
    out = Scenario([], [], [])
    for _ in range(n_frames):
        boxes = np.c_[state[:, :2], np.full(len(state), 0.75), np.tile(size, (len(state), 1)),
                      state[:, 2]]
        out.boxes.append(boxes)
        out.ids.append(np.arange(len(state)))
        out.points.append(np.concatenate([sample_in_boxes(boxes, points_per_box, rng), bg]))
        state[:, 2] += np.array(yaw_rates)
        heading = state[:, 2]
        state[:, 0] += np.array(speeds) * np.cos(heading)
        state[:, 1] += np.array(speeds) * np.sin(heading)
    return out


def sample_in_boxes(boxes: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniform points inside each box, stacked ``(K * n, 3)``."""
    parts = []
    for box in boxes:
        local = (rng.random((n, 3)) - 0.5) * box[3:6] * 0.95
        c, s = np.cos(box[6]), np.sin(box[6])
        xy = local[:, :2] @ np.array([[c, s], [-s, c]])
        parts.append(np.c_[xy + box[:2], local[:, 2] + box[2]])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def oracle_flow(scn: Scenario, frame: int) -> np.ndarray:
    """Exact flow of frame-1's points into ``frame``."""
    est = BoxOracleFlow(scn.boxes[frame - 1], scn.ids[frame - 1], scn.boxes[frame], scn.ids[frame])
    return est.estimate(scn.points[frame - 1], scn.points[frame])


def run(tracker, scn: Scenario, flow: str = "oracle", drop: dict[int, set[int]] | None = None):
    """Step ``tracker`` through ``scn``; returns per-frame FrameTracklets.

    ``flow``: "oracle" (exact), "zero" (zeros) or "none" (no points at all).
    ``drop``: frame -> ground-truth ids whose detection is missing that frame.
    """
    drop = drop or {}
    outputs = []
    for f in range(len(scn.boxes)):
        keep = ~np.isin(scn.ids[f], list(drop.get(f, set())))
        dets = FrameDetections.from_boxes(scn.boxes[f][keep], scores=np.ones(keep.sum()))
        if flow == "none":
            outputs.append(tracker.update(dets))
            continue
        fl = None
        if f > 0:
            fl = oracle_flow(scn, f) if flow == "oracle" else np.zeros((len(scn.points[f - 1]), 3))
        outputs.append(tracker.update(dets, points=scn.points[f], flow=fl))
    return outputs


def gt_to_track(scn: Scenario, outputs) -> list[dict[int, int]]:
    """Per frame: ground-truth id -> track id of the output matched to its detection."""
    from flowmot.boxes import iou3d

    result = []
    for f, out in enumerate(outputs):
        mapping = {}
        if len(out):
            iou = iou3d(scn.boxes[f], out.boxes_lidar)
            for g, gt_id in enumerate(scn.ids[f]):
                best = int(np.argmax(iou[g]))
                if iou[g, best] > 0.5:
                    mapping[int(gt_id)] = int(out.track_ids[best])
        result.append(mapping)
    return result


def id_switches(mapping: list[dict[int, int]]) -> int:
    """Times a ground-truth object's track id changes (gaps ignored)."""
    last: dict[int, int] = {}
    switches = 0
    for frame in mapping:
        for gt_id, track_id in frame.items():
            if gt_id in last and last[gt_id] != track_id:
                switches += 1
            last[gt_id] = track_id
    return switches
