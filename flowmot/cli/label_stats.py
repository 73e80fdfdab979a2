"""``flowmot label-stats``: statistics of a root's labels, simulated or real (docs/label_stats.md).

Prints one column per ``--data`` input (a simulated root, a KITTI tracking root, or a
folder of ``label_02`` files), and optionally writes them as JSON and draws the
histograms of all inputs overlaid in one PNG.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.label_stats import CATEGORIES

    parser.add_argument("--data", required=True, action="append", metavar="ROOT|FOLDER",
                        help="labels to summarise; give it twice (or more) to compare, the "
                             "first one being the reference (e.g. KITTI's train labels)")
    parser.add_argument("--name", action="append", default=None,
                        help="column name for each --data (default: the folder name)")
    parser.add_argument("--category", action="append", default=None, metavar="TYPE",
                        help=f"KITTI object type to summarise, repeatable "
                             f"(default {' '.join(CATEGORIES)})")
    parser.add_argument("--json", metavar="OUT", help="write the statistics as JSON")
    parser.add_argument("--plot", metavar="PNG", help="write the histograms as one PNG")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flowmot import label_stats
    from flowmot.errors import InputError
    from flowmot.io import atomic_write_json, check_output_file
    from flowmot.kitti import LABEL_TYPES

    names = args.name or [Path(p).resolve().name for p in args.data]
    if len(names) != len(args.data):
        raise InputError(f"--name given {len(names)} times for {len(args.data)} --data inputs")
    categories = args.category or list(label_stats.CATEGORIES)
    unknown = [c for c in categories if c not in LABEL_TYPES or c == "DontCare"]
    if unknown:
        raise InputError(f"--category: unknown type {unknown[0]!r}; valid: "
                         f"{', '.join(sorted(LABEL_TYPES - {'DontCare'}))}")
    for path, flag in ((args.json, "--json"), (args.plot, "--plot")):
        if path:
            check_output_file(path, flag)  # before reading the labels, not after
    summaries = [label_stats.summarise(p, categories, not args.no_progress) for p in args.data]
    print(label_stats.format_table(summaries, names))
    if args.json:
        atomic_write_json(args.json, dict(zip(names, summaries, strict=True)))
    if args.plot:
        label_stats.plot_comparison(summaries, names, args.plot)
    return 0
