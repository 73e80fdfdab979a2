"""FlowNet3D per pair on real scans, in CPU seconds: the whole cloud and the tracker's query.

The pairs are consecutive scans of a KITTI raw drive (the shared sample: HDL-64E, ~113 k
points a scan), reduced to FlowMOT's flow input (non-ground points of the widened camera
view, ~19 k). The query is what the online loop asks for: the frame-t-1 points within
``QUERY_MARGIN_M`` of boxes, here the car-sized clusters that ``bench_end_to_end.py``
uses as detections of a raw drive.

``bench_flow_query.py`` compares whole cloud and query for every estimator through the
online loop in wall time; this one splits FlowNet3D's network pass from its ego odometry.
CPU time (``time.process_time``) is printed beside wall time: on a shared machine the wall
time of one core includes other people's work, the CPU time does not. Run under
``taskset -c 0`` with one thread, as the one-core end-to-end figures:

    taskset -c 0 env OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/bench_flownet3d.py
        --kitti-raw ../shared/data/kitti-raw-2011_09_26-sample [--pairs 12]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def query_masks(drive, pairs: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(pc1, pc2, query mask of pc1) of the drive's first ``pairs`` consecutive pairs."""
    from bench_end_to_end import cluster_detections

    from flowmot import preprocess
    from flowmot.boxes import box_point_pairs
    from flowmot.online import QUERY_MARGIN_M

    out = []
    clouds = [preprocess.flow_input_points(drive.points(i)[:, :3]).astype(np.float32)
              for i in range(pairs + 1)]
    for i in range(pairs):
        boxes = cluster_detections(drive.points(i)[:, :3], preprocess.KITTI_HALF_FOV_DEG)
        grown = np.array(boxes.boxes_lidar, np.float64).reshape(-1, 7)
        grown[:, 3:6] += 2.0 * QUERY_MARGIN_M  # as the online loop grows its tracklets' boxes
        mask = np.zeros(len(clouds[i]), bool)
        mask[box_point_pairs(clouds[i], grown)[1]] = True
        out.append((clouds[i], clouds[i + 1], mask))
    return out


def timed(fn) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def main() -> None:
    from flowmot.flow.estimators import make_estimator
    from flowmot.kitti.raw import RawDrive

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kitti-raw", required=True, help="KITTI raw drive folder")
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--n-points", type=int, default=None, help="FlowNet3D sample size")
    args = ap.parse_args()
    torch.set_num_threads(1)
    pairs = query_masks(RawDrive(args.kitti_raw), args.pairs)
    options = {} if args.n_points is None else {"n_points": args.n_points}
    est = make_estimator("flownet3d", **options)
    est._network_flow(pairs[0][0], pairs[0][1])  # warm-up: first calls, compiled kernels
    frac = np.mean([q.mean() for _, _, q in pairs])
    print(f"{len(pairs)} pairs, {np.mean([len(p[0]) for p in pairs]):.0f} points a cloud, "
          f"query {100 * frac:.1f} % of them; {est.cache_key}")
    for label, fn in (
        ("network, whole cloud", lambda a, b, q: est._network_flow(a, b)),
        ("network, query", lambda a, b, q: est._network_flow(a, b, np.flatnonzero(q))),
        ("estimate (+ ego odometry), query", lambda a, b, q: est.estimate(a, b, query=q)),
    ):
        times = np.array([timed(lambda a=a, b=b, q=q, f=fn: f(a, b, q)) for a, b, q in pairs])
        print(f"{label:<34} CPU median {1e3 * np.median(times[:, 0]):6.1f} ms/pair, "
              f"wall median {1e3 * np.median(times[:, 1]):6.1f}")


if __name__ == "__main__":
    main()
