"""Tiny KITTI roots and results on disk, for the adapter and CLI tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowmot.kitti import TrackingRows, default_calib, write_calib, write_tracking

CALIB = default_calib()


def car_box(x: float, y: float = 0.0, l: float = 4.0, kind: str = "car") -> list[float]:
    """A LiDAR-frame box standing on the ground 1.73 m below the sensor."""
    w, h = (1.7, 1.5) if kind == "car" else (0.6, 1.75)
    return [x, y, -1.73 + h / 2, l, w, h, 0.3]


def rows(entries: list[tuple], with_score: bool) -> TrackingRows:
    """Rows from ``(frame, id, type, box_lidar[, score][, truncated, occluded])`` tuples."""
    if not entries:
        return TrackingRows.empty(with_score)
    parts = []
    for e in entries:
        frame, tid, kind, box = e[:4]
        rest = list(e[4:])
        score = np.array([rest.pop(0)]) if with_score else None
        trunc, occ = (rest + [0, 0])[:2]
        parts.append(TrackingRows.from_lidar_boxes(frame, [tid], [kind], np.array([box]),
                                                   CALIB, score=score, truncated=trunc,
                                                   occluded=occ))
    return TrackingRows.concat(parts)


def dontcare(frame: int, bbox: list[float]) -> TrackingRows:
    return TrackingRows(
        frame=[frame], track_id=[-1], type=["DontCare"], truncated=[-1], occluded=[-1],
        alpha=[-10.0], bbox=[bbox], dims_hwl=[[-1.0, -1.0, -1.0]],
        location=[[-1000.0, -1000.0, -1000.0]], rotation_y=[-10.0],
    )


def write_case(
    tmp: Path,
    labels: dict[str, TrackingRows],
    results: dict[str, TrackingRows],
) -> tuple[Path, Path]:
    """Write ``root`` (labels, calib, splits/val.txt) and ``results/data``."""
    root, res = tmp / "root", tmp / "results"
    for seq, gt in labels.items():
        write_calib(root / "training" / "calib" / f"{seq}.txt", CALIB)
        write_tracking(root / "training" / "label_02" / f"{seq}.txt", gt)
    for seq, trk in results.items():
        write_tracking(res / "data" / f"{seq}.txt", trk)
    (root / "splits").mkdir(parents=True, exist_ok=True)
    (root / "splits" / "val.txt").write_text("".join(f"{s}\n" for s in labels))
    return root, res


def four_cars(n_frames: int = 30) -> list[tuple]:
    """Label entries: 4 cars, each present in every frame."""
    return [(f, i, "Car", car_box(10 + 7 * i, 2.0 * (i % 2) - 1.0)) for f in range(n_frames)
            for i in range(4)]


def as_results(entries: list[tuple], score: float = 0.5, id_offset: int = 100) -> list[tuple]:
    """The same boxes as tracker output (ids shifted), with a score."""
    return [(f, tid + id_offset, kind, box, score) for f, tid, kind, box, *_ in entries]
