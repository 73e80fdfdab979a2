"""Scene flow of the whole cloud against the query path, per estimator, on a KITTI raw drive.

FlowMOT reads flow only in (0.5 m around) its tracklets' boxes. Without an on-disk cache
(``flowmot track --no-cache``, the RL ``tracks`` observation, a live env) the online loop
asks only for those rows; with a cache it asks for, and stores, the whole cloud, which
later runs (other trackers' settings, frame rates, ``flowmot view``'s arrows) reuse. This
prints what the whole cloud costs over the query on the same pairs: FlowMOT through
``flowmot.online.OnlineLoop`` on the drive's first ``--frames`` scans, with car-sized
clusters of each scan as detections (``bench_end_to_end.cluster_detections``, made before
the clock starts), the two modes alternated ``--repeats`` times so that load drifts hit
both alike.

    PYTHONPATH=. python benchmarks/bench_flow_query.py --kitti-raw DRIVE
        [--flows icp flownet3d] [--frames 16] [--repeats 2] [--cores 1]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_end_to_end import cluster_detections, pin  # noqa: E402


def flow_ms_per_pair(flow: str, frames: list, query_margin: float | None) -> float:
    """Mean estimator milliseconds per computed pair over one run of the loop."""
    from flowmot.online import OnlineLoop, flow_source
    from flowmot.track import TRACKERS

    source = flow_source(flow)
    loop = OnlineLoop(TRACKERS.create("flowmot"), source, query_margin=query_margin)
    for frame in frames:
        loop.step(frame)
    stats = source.cache.stats
    return 1e3 * stats.compute_s / max(1, stats.misses)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kitti-raw", type=Path, required=True, help="KITTI raw drive folder")
    parser.add_argument("--flows", nargs="+", default=["icp", "flownet3d"])
    parser.add_argument("--frames", type=int, default=16, help="scans from the drive's start")
    parser.add_argument("--repeats", type=int, default=2, help="alternations of the two modes")
    parser.add_argument("--cores", type=int, default=0,
                        help="pin to this many CPUs with thread pools of that size (0: as is)")
    args = parser.parse_args()
    if args.cores > 0:
        pin(args.cores)
        import torch

        torch.set_num_threads(args.cores)
    import numpy as np

    from flowmot import preprocess
    from flowmot.kitti.raw import RawDrive
    from flowmot.online import QUERY_MARGIN_M, Frame

    drive = RawDrive(args.kitti_raw)
    frames = []
    for i in range(min(args.frames, len(drive))):
        points = drive.points(i)[:, :3].astype(np.float64)
        frames.append(Frame(drive.frame_ids[i],
                            cluster_detections(points, preprocess.KITTI_HALF_FOV_DEG), points))
    print(f"{len(frames)} scans of {args.kitti_raw.name}; load {os.getloadavg()[0]:.1f}")
    print("| flow | query ms / pair | whole cloud ms / pair | whole / query |")
    print("| --- | ---: | ---: | ---: |")
    for flow in args.flows:
        times: dict[str, list[float]] = {"query": [], "whole": []}
        for _ in range(args.repeats):
            times["query"].append(flow_ms_per_pair(flow, frames, QUERY_MARGIN_M))
            times["whole"].append(flow_ms_per_pair(flow, frames, None))
        query, whole = (float(np.median(times[k])) for k in ("query", "whole"))
        print(f"| `{flow}` | {query:.1f} | {whole:.1f} | {whole / query:.2f} |", flush=True)


if __name__ == "__main__":
    main()
