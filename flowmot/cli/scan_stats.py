"""``flowmot scan-stats``: statistics of LiDAR scans, simulated or real (docs/lidar_sim.md).

Prints one column per ``--data`` input (a simulated root, a KITTI tracking root, a KITTI
raw drive or a folder of ``.bin`` scans), and optionally writes them as JSON and draws
the histograms of all inputs overlaid in one PNG.
"""

from __future__ import annotations

import argparse

from flowmot.cli.args import int_range


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, action="append", metavar="ROOT|FOLDER",
                        help="scans to summarise; give it twice (or more) to compare, the "
                             "first one being the reference (e.g. the real sample)")
    parser.add_argument("--name", action="append", default=None,
                        help="column name for each --data (default: the folder name)")
    parser.add_argument("--max-scans", type=int_range(0), default=40,
                        help="scans per input, spread evenly over its files (40; 0: all)")
    parser.add_argument("--rays-per-scan", type=int_range(1), default=None,
                        help="rays a revolution, for the no-return share (64 x 2000)")
    parser.add_argument("--json", metavar="OUT", help="write the statistics as JSON")
    parser.add_argument("--plot", metavar="PNG", help="write the histograms as one PNG")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flowmot import scan_stats
    from flowmot.errors import InputError
    from flowmot.io import atomic_write_json, check_output_file

    rays = scan_stats.RAYS_PER_SCAN if args.rays_per_scan is None else args.rays_per_scan
    names = args.name or [Path(p).resolve().name for p in args.data]
    if len(names) != len(args.data):
        raise InputError(f"--name given {len(names)} times for {len(args.data)} --data inputs")
    for path, flag in ((args.json, "--json"), (args.plot, "--plot")):
        if path:
            check_output_file(path, flag)  # before reading the scans, not after
    summaries = [scan_stats.summarise(p, args.max_scans or None, rays, not args.no_progress)
                 for p in args.data]
    print(scan_stats.format_table(summaries, names))
    if args.json:
        atomic_write_json(args.json, dict(zip(names, summaries, strict=True)))
    if args.plot:
        scan_stats.plot_comparison(summaries, names, args.plot)
    return 0
