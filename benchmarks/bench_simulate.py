"""Benchmark: ``flowmot simulate`` end to end, and where the time goes.

Prints frames per second of whole sequences (traffic, scan, labels, flow,
detections, writing), single process, then the share of each stage from a
cProfile run of the same work, then the throughput of ``--workers 2``.

Usage:
    python benchmarks/bench_simulate.py [--frames 60] [--sequences 2] [--lidar hdl64e]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import tempfile
import time
from pathlib import Path

from flowmot.datasets import SimulationSettings, simulate_dataset

# (label, file suffix, function name) of the stages reported, matched in the profile.
STAGES = [
    ("traffic (highway-env step)", "highway_env/envs/common/abstract.py", "step"),
    ("scene build (actors)", "envs/lidar_env.py", "_snapshot"),
    ("ray casting (lidar_sim)", "lidar_sim/raycast.py", "cast_scan"),
    ("scene flow (lidar_sim)", "lidar_sim/flow.py", "scene_flow"),
    ("labels (view, trunc., occl.)", "flowmot/datasets/export.py", "_frame_labels"),
    ("detections", "flowmot/datasets/export.py", "_frame_detections"),
    ("write velodyne .bin", "flowmot/kitti/velodyne.py", "write_velodyne"),
    ("write scene-flow .npz", "flowmot/datasets/npz.py", "save_npz"),
    ("env reset (roads, roadside)", "envs/lidar_env.py", "reset"),
]


def run(root: Path, settings: SimulationSettings, workers: int = 1) -> tuple[float, float]:
    """Wall time and CPU time (this process and its worker processes) of one simulate run."""
    if root.exists():
        shutil.rmtree(root)
    t0, start = os.times(), time.perf_counter()
    simulate_dataset(root, settings, workers=workers, show_progress=False)
    wall, t1 = time.perf_counter() - start, os.times()
    cpu = sum(t1[i] - t0[i] for i in range(4))  # user, system, children user, children system
    return wall, cpu


def stage_times(stats: pstats.Stats) -> dict[str, float]:
    out = {}
    for label, suffix, name in STAGES:
        total = 0.0
        for (filename, _, func), (_, _, _, cumtime, _) in stats.stats.items():
            if func == name and filename.replace(os.sep, "/").endswith(suffix):
                total += cumtime
        out[label] = total
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--sequences", type=int, default=2)
    parser.add_argument("--lidar", default="hdl64e")
    parser.add_argument("--env", default="highway")
    args = parser.parse_args()
    settings = SimulationSettings(env=args.env, sequences=args.sequences, frames=args.frames,
                                  lidar=args.lidar, seed=0)
    frames = args.sequences * args.frames
    tmp = Path(tempfile.mkdtemp(prefix="bench_simulate_"))
    try:
        run(tmp / "warm", SimulationSettings(sequences=1, frames=2, lidar=args.lidar))  # imports
        wall, cpu = run(tmp / "one", settings)
        print(f"{args.env}, {args.lidar}, {args.sequences} x {args.frames} frames, 1 process: "
              f"wall {wall:.2f} s = {frames / wall:.1f} frames/s; "
              f"CPU {cpu:.2f} s = {frames / cpu:.1f} frames per CPU-second "
              f"({1000 * cpu / frames:.1f} ms/frame); load average {os.getloadavg()[0]:.1f}")

        profiler = cProfile.Profile()
        profiler.enable()
        run(tmp / "prof", settings)
        profiler.disable()
        stats = pstats.Stats(profiler)
        total = stats.total_tt
        print(f"\nwhere the time goes (cProfile, {total:.2f} s total incl. profiler overhead):")
        for label, seconds in stage_times(stats).items():
            print(f"  {label:32s} {1000 * seconds / frames:7.1f} ms/frame  "
                  f"{100 * seconds / total:5.1f} %")

        if os.cpu_count() and os.cpu_count() >= 2:
            wall2, cpu2 = run(tmp / "two", settings, workers=2)
            print(f"\n--workers 2: wall {wall2:.2f} s = {frames / wall2:.1f} frames/s "
                  f"(x{wall / wall2:.2f} vs 1 process), CPU {cpu2:.2f} s = "
                  f"{frames / cpu2:.1f} frames per CPU-second")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
