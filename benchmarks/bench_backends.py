"""Benchmark: the Ray backend's overhead against the local process pool, on one grid.

Runs the same small sweep twice from scratch — ``--backend local --workers 2`` and
``--backend ray --workers 2`` (a private Ray started by the sweep, as a user's first run
does) — and prints both wall times and their ratio, then checks that the two runs wrote
the same cells.

Usage:
    python benchmarks/bench_backends.py [--seeds 4] [--frames 30] [--lidar hdl64e]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from flowmot.backends import Backend
from flowmot.experiments.sweep import make_cells, run_sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4, help="simulated roots = Ray tasks (4)")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--lidar", default="hdl64e")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    cells = make_cells(["highway"], [1.0], range(args.seeds), [10, 5], ["none"],
                       ["flowmot", "ab3dmot"], ["nn"])
    sim_flags = {"sequences": 1, "frames": args.frames, "lidar": args.lidar, "hz": 10}
    work = Path(tempfile.mkdtemp(prefix="bench_backends_"))
    walls, tables = {}, {}
    try:
        for name in ("local", "ray"):
            out = work / "sweep"
            start = time.perf_counter()
            run_sweep(out, cells, sim_flags, backend=Backend(name, args.workers))
            walls[name] = time.perf_counter() - start
            tables[name] = json.loads((out / "sweep.json").read_text())
            shutil.rmtree(out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"grid: {len(cells)} cells on {args.seeds} roots of 1 x {args.frames} {args.lidar} "
          f"frames, {args.workers} workers")
    for name, wall in walls.items():
        print(f"  {name:<6} {wall:7.1f} s wall")
    print(f"  ray / local = {walls['ray'] / walls['local']:.3f} "
          f"(overhead {100 * (walls['ray'] / walls['local'] - 1):+.1f} %)")
    print(f"  same sweep.json: {tables['local'] == tables['ray']}")


if __name__ == "__main__":
    main()
