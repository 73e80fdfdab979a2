"""Synthetic KITTI labels and tracking results, for the evaluator's tests and benchmark.

Writes a KITTI-layout root (``training/{label_02,calib,oxts}``) and a RESULTS
folder (``data/SSSS.txt``) with a tracker that is good but imperfect: box
noise, missed frames, an occasional identity switch, false-positive tracks,
a track score per object. Objects move at constant velocity in the camera's
field of view; some labels are Van, truncated or DontCare, so every rule of
the adapter is exercised. Same seed, same bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# category -> (share of objects, (l, w, h) metres, speed m/frame)
_KINDS = {
    "Car": (0.62, (4.2, 1.7, 1.5), 0.9),
    "Van": (0.08, (5.0, 2.0, 2.1), 0.9),
    "Pedestrian": (0.2, (0.8, 0.6, 1.75), 0.12),
    "Cyclist": (0.1, (1.8, 0.6, 1.7), 0.4),
}


def _sequence_objects(rng: np.random.Generator, n_frames: int, per_frame: float) -> list[dict]:
    """Objects with birth frame, lifetime, type and a constant-velocity LiDAR-frame track."""
    names = list(_KINDS)
    share = np.array([_KINDS[n][0] for n in names])
    mean_life = 60.0
    n_objects = max(1, int(round(per_frame * n_frames / mean_life)) + int(per_frame))
    objects = []
    for k in range(n_objects):
        kind = names[rng.choice(len(names), p=share / share.sum())]
        life = int(np.clip(rng.exponential(mean_life), 5, n_frames))
        start = int(rng.integers(-life // 2, n_frames - 2)) if k >= per_frame else 0
        size = np.array(_KINDS[kind][1]) * rng.uniform(0.9, 1.1, 3)
        speed = _KINDS[kind][2] * rng.uniform(0.3, 1.2)
        yaw = rng.uniform(-np.pi, np.pi)
        x0, y0 = rng.uniform(8, 45), rng.uniform(-8, 8)
        objects.append({"id": k, "type": kind, "start": max(0, start),
                        "end": min(n_frames, start + life), "size": size,
                        "yaw": yaw, "pos": np.array([x0, y0]),
                        "vel": speed * np.array([np.cos(yaw), np.sin(yaw)])})
    return objects


def write_synthetic(
    root: str | Path,
    results: str | Path,
    sequences: dict[str, int],
    objects_per_frame: float = 10.0,
    seed: int = 0,
) -> None:
    """Write labels (root) and tracker results (results/data) for ``{sequence: n_frames}``.

    Also writes ``root/splits/val.txt`` listing the sequences.
    """
    from flowmot.kitti import (
        TrackingRows,
        calib_path,
        default_calib,
        label_path,
        oxts_path,
        poses_to_oxts,
        results_path,
        split_path,
        write_calib,
        write_oxts,
        write_split_file,
        write_tracking,
    )

    rng = np.random.default_rng(seed)
    calib = default_calib()
    for seq, n_frames in sequences.items():
        write_calib(calib_path(root, seq), calib)
        poses = np.repeat(np.eye(4)[None], n_frames, axis=0)  # fixes the frame count
        poses[:, 0, 3] = np.arange(n_frames, dtype=np.float64)
        write_oxts(oxts_path(root, seq), poses_to_oxts(poses, (49.0, 8.4, 110.0), hz=10.0))
        objects = _with_tracks(rng, _sequence_objects(rng, n_frames, objects_per_frame))
        gt_parts, trk_parts = [], []
        for f in range(n_frames):
            gt, trk = _frame_rows(rng, f, objects, calib)
            gt_parts += gt
            trk_parts += trk
        write_tracking(label_path(root, seq),
                       TrackingRows.concat(gt_parts) if gt_parts else TrackingRows.empty())
        write_tracking(results_path(results, seq),
                       TrackingRows.concat(trk_parts) if trk_parts else TrackingRows.empty(True))
    write_split_file(split_path(root, "val"), list(sequences))


def _with_tracks(rng: np.random.Generator, objects: list[dict]) -> list[dict]:
    """The tracker's side of each object: one track id per stretch, a score per track, and
    for 5 % an identity switch at a random frame (-1: none)."""
    next_track = 1
    for obj in objects:
        obj["track"] = next_track
        obj["score"] = float(rng.uniform(0.3, 1.0))
        obj["switch"] = int(rng.integers(obj["start"], obj["end"])) if rng.random() < 0.05 \
            else -1
        next_track += 2
    return objects


def _frame_rows(rng: np.random.Generator, f: int, objects: list[dict], calib) -> tuple:
    """Frame ``f``'s label rows and result rows: the visible objects (truncation,
    occlusion, 6 % missed, box noise, half the vans typed Car), false positives and
    DontCare boxes."""
    from flowmot.kitti import TrackingRows, image_boxes

    gt_parts, trk_parts = [], []
    alive = [o for o in objects if o["start"] <= f < o["end"]]
    if alive:
        boxes = np.array([[*(o["pos"] + o["vel"] * (f - o["start"])), -0.8,
                           *o["size"], o["yaw"]] for o in alive])
        boxes[:, 2] = -1.73 + boxes[:, 5] / 2
        visible = image_boxes(boxes, calib)[1]
        alive = [o for o, v in zip(alive, visible, strict=True) if v]
        boxes = boxes[visible]
    if alive:
        trunc = (rng.random(len(alive)) < 0.05).astype(int)
        occ = rng.choice(4, size=len(alive), p=[0.6, 0.25, 0.12, 0.03])
        gt_parts.append(TrackingRows.from_lidar_boxes(
            f, [o["id"] for o in alive], [o["type"] for o in alive], boxes, calib,
            truncated=trunc, occluded=occ))
        seen = rng.random(len(alive)) > 0.06
        noisy = boxes.copy()
        noisy[:, :2] += rng.normal(0, 0.15, (len(alive), 2))
        noisy[:, 3:6] *= rng.uniform(0.93, 1.07, (len(alive), 3))
        noisy[:, 6] += rng.normal(0, 0.05, len(alive))
        ids = [o["track"] + (1 if 0 <= o["switch"] <= f else 0) for o in alive]
        types = ["Car" if o["type"] == "Van" and rng.random() < 0.5 else o["type"]
                 for o in alive]
        sel = np.flatnonzero(seen)
        if len(sel):
            scores = np.array([alive[i]["score"] for i in sel])
            scores = scores + rng.normal(0, 0.02, len(sel))
            trk_parts.append(TrackingRows.from_lidar_boxes(
                f, np.array(ids)[sel], [types[i] for i in sel], noisy[sel], calib,
                score=scores))
    n_fp = rng.poisson(0.6)
    if n_fp:
        fp = np.column_stack([rng.uniform(8, 50, n_fp), rng.uniform(-10, 10, n_fp),
                              np.full(n_fp, -0.98), np.full(n_fp, 4.0),
                              np.full(n_fp, 1.7), np.full(n_fp, 1.5),
                              rng.uniform(-np.pi, np.pi, n_fp)])
        trk_parts.append(TrackingRows.from_lidar_boxes(
            f, 100000 + f * 10 + np.arange(n_fp), ["Car"] * n_fp, fp, calib,
            score=rng.uniform(0.0, 0.4, n_fp)))
    n_dc = rng.poisson(0.7)
    if n_dc:
        x1, y1 = rng.uniform(0, 1100, n_dc), rng.uniform(100, 250, n_dc)
        bbox = np.column_stack([x1, y1, x1 + rng.uniform(20, 120, n_dc),
                                y1 + rng.uniform(15, 60, n_dc)])
        gt_parts.append(TrackingRows(
            frame=np.full(n_dc, f), track_id=np.full(n_dc, -1), type=["DontCare"] * n_dc,
            truncated=np.full(n_dc, -1), occluded=np.full(n_dc, -1),
            alpha=np.full(n_dc, -10.0), bbox=bbox, dims_hwl=np.full((n_dc, 3), -1.0),
            location=np.full((n_dc, 3), -1000.0), rotation_y=np.full(n_dc, -10.0)))
    return gt_parts, trk_parts
