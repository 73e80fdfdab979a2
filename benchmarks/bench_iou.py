"""3D IoU matrix of 100 x 100 boxes: flowmot.boxes.iou3d vs a per-pair shapely loop.

Run: python benchmarks/bench_iou.py
Prints both times and their ratio from the same run.
"""

from __future__ import annotations

import time

import numpy as np
from shapely.geometry import Polygon

from flowmot.boxes import bev_corners, giou3d, iou3d


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    centres = np.column_stack([rng.uniform(-15, 15, (n, 2)), rng.uniform(-0.5, 0.5, n)])
    sizes = np.column_stack(
        [rng.uniform(3, 5, n), rng.uniform(1.5, 2, n), rng.uniform(1.4, 1.8, n)]
    )
    return np.column_stack([centres, sizes, rng.uniform(-np.pi, np.pi, n)])


def shapely_iou3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    corners_a, corners_b = bev_corners(a), bev_corners(b)
    out = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        poly_a = Polygon(corners_a[i])
        for j in range(len(b)):
            inter = poly_a.intersection(Polygon(corners_b[j])).area
            low = max(a[i, 2] - a[i, 5] / 2, b[j, 2] - b[j, 5] / 2)
            high = min(a[i, 2] + a[i, 5] / 2, b[j, 2] + b[j, 5] / 2)
            volume = inter * max(0.0, high - low)
            out[i, j] = volume / (np.prod(a[i, 3:6]) + np.prod(b[j, 3:6]) - volume)
    return out


def best_of(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 100), random_boxes(rng, 100)
    assert np.allclose(iou3d(a, b), shapely_iou3d(a, b), atol=1e-9)
    t_ours = best_of(lambda: iou3d(a, b), 20)
    t_giou = best_of(lambda: giou3d(a, b), 3)
    t_shapely = best_of(lambda: shapely_iou3d(a, b), 3)
    print(f"iou3d 100x100 (vectorised):   {t_ours * 1e3:8.2f} ms")
    print(f"giou3d 100x100 (vectorised):  {t_giou * 1e3:8.2f} ms")
    print(f"per-pair shapely loop:        {t_shapely * 1e3:8.2f} ms")
    print(f"speed-up iou3d vs shapely:    {t_shapely / t_ours:8.1f}x")


if __name__ == "__main__":
    main()
