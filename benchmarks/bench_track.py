"""Tracker-only speed: FlowMOT and AB3DMOT side by side on one synthetic run.

~30 objects a frame under a unicycle model, noisy detections with misses and
false positives, ~20k non-ground points a frame whose exact flow is computed
*before* timing (flow estimation is excluded, as in AB3DMOT's FPS). Prints
frames per second of ``update`` for each tracker (best of ``--repeats`` runs,
wall clock and process CPU time, the latter less disturbed by a shared
machine) and their ratio.

    PYTHONPATH=. python benchmarks/bench_track.py [--frames 300] [--objects 30] [--points 20000]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from flowmot.flow.oracle import BoxOracleFlow
from flowmot.track import AB3DMOTTracker, FlowMOTTracker, FrameDetections


def make_sequence(frames: int, objects: int, points: int, seed: int):
    """Ground-truth boxes, noisy detections, clouds and their exact flow per frame."""
    rng = np.random.default_rng(seed)
    state = np.c_[rng.uniform(5, 70, objects), rng.uniform(-30, 30, objects),
                  rng.uniform(-np.pi, np.pi, objects)]
    speed = rng.uniform(0, 2.5, objects)
    turn = rng.normal(0, 0.03, objects)
    per_box = max(1, points // (4 * objects))
    n_bg = points - per_box * objects
    background = np.c_[rng.uniform(0, 80, (n_bg, 2)) - [0, 40], rng.uniform(0.2, 3, n_bg)]
    seq = []
    for _ in range(frames):
        boxes = np.c_[state[:, :2], np.full(objects, 0.8), np.tile([4.2, 1.8, 1.6], (objects, 1)),
                      state[:, 2]]
        local = (rng.random((objects, per_box, 3)) - 0.5) * boxes[:, None, 3:6]
        c, s = np.cos(boxes[:, 6])[:, None], np.sin(boxes[:, 6])[:, None]
        obj = np.stack([c * local[..., 0] - s * local[..., 1] + boxes[:, None, 0],
                        s * local[..., 0] + c * local[..., 1] + boxes[:, None, 1],
                        local[..., 2] + boxes[:, None, 2]], axis=-1).reshape(-1, 3)
        cloud = np.concatenate([obj, background])
        seen = rng.random(objects) > 0.05
        det = boxes[seen] + rng.normal(0, [0.1, 0.1, 0.05, 0.1, 0.05, 0.05, 0.03],
                                       (seen.sum(), 7))
        fp = np.c_[rng.uniform(0, 80, (2, 2)), np.zeros(2), np.tile([4, 1.8, 1.5], (2, 1)),
                   np.zeros(2)]
        det = np.concatenate([det, fp])
        seq.append((boxes, cloud, FrameDetections.from_boxes(det, scores=rng.random(len(det)))))
        state[:, 2] += turn
        state[:, 0] += speed * np.cos(state[:, 2])
        state[:, 1] += speed * np.sin(state[:, 2])
        # an object leaving the 80 m x 80 m area re-enters on the other side (a birth and a
        # death for the trackers), so the scene keeps ~30 objects in range
        state[:, 0] = np.mod(state[:, 0], 80.0)
        state[:, 1] = np.mod(state[:, 1] + 40.0, 80.0) - 40.0
    flows = [None]
    ids = np.arange(objects)
    for f in range(1, frames):
        # a wrapped object's flow is a jump across the area: its next box holds no points
        est = BoxOracleFlow(seq[f - 1][0], ids, seq[f][0], ids)
        flows.append(est.estimate(seq[f - 1][1], seq[f][1]))
    return seq, flows


def time_tracker(tracker, seq, flows) -> tuple[float, float, int]:
    """Wall and CPU seconds of ``update`` over the sequence, and the tracklets output."""
    outputs = 0
    start, start_cpu = time.perf_counter(), time.process_time()
    for (_, cloud, dets), flow in zip(seq, flows, strict=True):
        outputs += len(tracker.update(dets, points=cloud, flow=flow))
    return time.perf_counter() - start, time.process_time() - start_cpu, outputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--points", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="runs per tracker (best kept)")
    args = parser.parse_args()
    seq, flows = make_sequence(args.frames, args.objects, args.points, args.seed)
    n_det = np.mean([len(d) for _, _, d in seq])
    print(f"{args.frames} frames, {n_det:.1f} detections/frame, {args.points} points/frame, "
          f"{platform.processor() or platform.machine()}")
    results = {}
    for name, make in (("FlowMOT", FlowMOTTracker), ("AB3DMOT", AB3DMOTTracker)):
        time_tracker(make(), seq[:20], flows[:20])  # warm-up
        best_wall = best_cpu = float("inf")
        for _ in range(args.repeats):  # best of: the least disturbed by other processes
            wall, cpu, outputs = time_tracker(tracker := make(), seq, flows)
            best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
        results[name] = (args.frames / best_wall, args.frames / best_cpu)
        extra = ""
        if isinstance(tracker, FlowMOTTracker):
            extra = (f", predicted from flow {tracker.flow_predictions}, "
                     f"by fallback {tracker.fallback_predictions}")
        print(f"{name:8s} {results[name][0]:7.1f} frames/s wall, {results[name][1]:7.1f} "
              f"frames/s CPU ({1e3 * best_wall / args.frames:.2f} ms/frame wall, "
              f"{outputs / args.frames:.1f} tracklets out/frame{extra})")
    print(f"ratio FlowMOT/AB3DMOT speed: {results['FlowMOT'][0] / results['AB3DMOT'][0]:.2f} "
          f"wall, {results['FlowMOT'][1] / results['AB3DMOT'][1]:.2f} CPU")


if __name__ == "__main__":
    main()
