"""KITTI I/O costs: flowmot.kitti readers against the bare numpy equivalents.

Run: python benchmarks/bench_kitti_io.py   (installed project, or PYTHONPATH=.)
Prints per-call times and the overhead ratios of the validating readers
(error messages naming file and line) over unchecked numpy reads, from one run.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from flowmot.kitti import (
    Detections,
    TrackingRows,
    default_calib,
    image_boxes,
    read_detections,
    read_tracking,
    read_velodyne,
    write_detections,
    write_tracking,
    write_velodyne,
)


def best_of(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([
        rng.uniform(2, 60, n), rng.uniform(-20, 20, n), rng.uniform(-2, 0, n),
        rng.uniform(3, 5, n), rng.uniform(1.5, 2, n), rng.uniform(1.4, 1.8, n),
        rng.uniform(-np.pi, np.pi, n),
    ])  # fmt: skip


def main() -> None:
    rng = np.random.default_rng(0)
    calib = default_calib()
    folder = Path(tempfile.mkdtemp())
    points = rng.normal(size=(120_000, 4)).astype(np.float32)
    write_velodyne(folder / "000000.bin", points)
    t_ours = best_of(lambda: read_velodyne(folder / "000000.bin"))
    t_numpy = best_of(lambda: np.fromfile(folder / "000000.bin", np.float32).reshape(-1, 4))
    t_write = best_of(lambda: write_velodyne(folder / "000001.bin", points))
    print(
        f"velodyne 120k points: read {t_ours * 1e3:.2f} ms, np.fromfile "
        f"{t_numpy * 1e3:.2f} ms (x{t_ours / t_numpy:.1f}), atomic write {t_write * 1e3:.2f} ms"
    )

    n = 20_000
    boxes = random_boxes(rng, n)
    rows = TrackingRows.from_lidar_boxes(rng.integers(0, 800, n), np.arange(n), ["Car"] * n,
                                         boxes, calib, score=rng.normal(size=n))  # fmt: skip
    write_tracking(folder / "results.txt", rows)
    t_read = best_of(lambda: read_tracking(folder / "results.txt"), 3)
    t_loadtxt = best_of(
        lambda: np.loadtxt(folder / "results.txt", usecols=[0, 1, *range(3, 18)]), 3
    )
    t_write = best_of(lambda: write_tracking(folder / "copy.txt", rows), 3)
    print(
        f"results {n} rows: read_tracking {t_read * 1e3:.0f} ms, np.loadtxt (no checks) "
        f"{t_loadtxt * 1e3:.0f} ms (x{t_read / t_loadtxt:.2f}), write {t_write * 1e3:.0f} ms"
    )

    dets = Detections.from_lidar_boxes(rng.integers(0, 800, n), "Car", boxes,
                                       rng.normal(size=n), calib)  # fmt: skip
    write_detections(folder / "dets.txt", dets)
    t_read = best_of(lambda: read_detections(folder / "dets.txt"), 3)
    t_loadtxt = best_of(lambda: np.loadtxt(folder / "dets.txt", delimiter=","), 3)
    print(
        f"detections {n} rows: read_detections {t_read * 1e3:.0f} ms, np.loadtxt "
        f"{t_loadtxt * 1e3:.0f} ms (x{t_read / t_loadtxt:.2f})"
    )

    t_boxes = best_of(lambda: image_boxes(boxes, calib), 3)
    print(
        f"image_boxes {n} boxes (3D clipping + projection): {t_boxes * 1e3:.1f} ms "
        f"({t_boxes / n * 1e6:.2f} us a box)"
    )


if __name__ == "__main__":
    main()
