"""Benchmark: replayed KITTI frames per CPU-second (``flowmot simulate --replay``).

Replays one sequence of a KITTI tracking root (default: the real train labels' 0017, 145
frames, ego path from the labels) into a temporary root and prints the CPU time per frame
of everything the replay does (reading, ego estimate, static world, casts, flow,
detections, writes); numba's compiled loops come from its cache (run it twice).

Run (one core):  taskset -c 0 python benchmarks/bench_replay.py [--root R --sequence S]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a plain checkout
from flowmot.datasets.replay import ReplaySettings, replay_dataset  # noqa: E402

REAL = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
        / "kitti-tracking-train-labels")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REAL), help="KITTI tracking root (the real labels)")
    ap.add_argument("--sequence", default="0017")
    ap.add_argument("--lidar", default="hdl64e")
    ap.add_argument("--world", default="roadside", choices=("roadside", "flat"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        warm = ReplaySettings(str(Path(args.root).resolve()), (args.sequence,), args.lidar,
                              world=args.world)
        c0 = time.process_time()
        records = replay_dataset(Path(tmp) / "out", warm, show_progress=False)
        cpu = time.process_time() - c0
    frames = records[0]["frames"]
    print(f"replay of {args.sequence} ({frames} frames, {args.lidar}, world {args.world}, "
          f"oxts from {records[0]['oxts']}): {cpu:.1f} CPU s, {1e3 * cpu / frames:.1f} ms a "
          f"frame, {frames / cpu:.1f} frames per CPU-second (numba caches warm)")


if __name__ == "__main__":
    main()
