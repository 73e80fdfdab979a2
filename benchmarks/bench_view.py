"""Benchmark: ``flowmot view --save`` on one sequence: seconds (wall and CPU) and MB.

Times :func:`flowmot.view.record.record_scene` (what ``flowmot view --save`` runs after its
imports) for a few option sets, and, apart, reading the frames alone
(:func:`flowmot.view.scene_frames`: scans, the clouds FlowMOT used, boxes), so the share
of Rerun's logging and writing shows. CPU seconds are the process's (all threads), a
figure a loaded machine does not inflate as it does wall time.

Usage (the 100-frame HDL-64E target: <= 15 s, <= 300 MB)::

    flowmot simulate --out /tmp/v100 --sequences 1 --frames 100 --seed 0 --val-fraction 0
    flowmot track --data /tmp/v100 --out /tmp/v100_res/flowmot_nn --flow nn --split all
    flowmot track --data /tmp/v100 --out /tmp/v100_res/ab3dmot --tracker ab3dmot --split all
    python benchmarks/bench_view.py --data /tmp/v100 \\
        --results /tmp/v100_res/flowmot_nn /tmp/v100_res/ab3dmot
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from flowmot.view import ViewOptions, open_scene, scene_frames
from flowmot.view.record import record_scene

VARIANTS = {
    "defaults (flow arrows from the cache)": ({}, "auto"),
    "--flow none": ({}, "none"),
    "--max-points 40000": ({"max_points": 40000}, "auto"),
    "--every 2": ({"every": 2}, "auto"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--results", type=Path, nargs="+", default=[])
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"{'variant':<40} {'frames':>6} {'wall s':>7} {'CPU s':>7} {'MB':>7}")
    with tempfile.TemporaryDirectory() as folder:
        for name, (options, flow) in VARIANTS.items():
            scene = open_scene(args.data, args.results, flow=flow,
                               options=ViewOptions(**options))
            wall, cpu = time.perf_counter(), time.process_time()
            stats = record_scene(scene, save=Path(folder) / "bench.rrd", progress=False)
            print(f"{name:<40} {stats.frames:>6d} {time.perf_counter() - wall:>7.1f} "
                  f"{time.process_time() - cpu:>7.1f} {stats.bytes / 1e6:>7.1f}")
        scene = open_scene(args.data, args.results)
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in scene_frames(scene):
            pass
        print(f"{'reading the frames alone (defaults)':<40} {len(scene.frames):>6d} "
              f"{time.perf_counter() - wall:>7.1f} {time.process_time() - cpu:>7.1f}")


if __name__ == "__main__":
    main()
