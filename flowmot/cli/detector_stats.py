"""``flowmot detector-stats``: how a root's detections err against its labels (docs/detector.md).

The statistics of PointRCNN's KITTI reference (docs/detector.md) with exactly its
definitions, the detection statistics and those that bear on tracking (miss placement, TP
IoU quantiles, scores, FP structure, error memory), printed as a table (``--reference``
adds PointRCNN's numbers and the tolerances), written as JSON (``--json``) and drawn as a
PNG (``--plot``, default next to the JSON): recall vs range, the miss-run histogram, the
error autocorrelation.
"""

from __future__ import annotations

import argparse

CATEGORIES = ("Car", "Pedestrian", "Cyclist")


def add_source_arguments(parser: argparse.ArgumentParser) -> None:
    """--data, --detections, --detections-root, --split (shared with fit-detector)."""
    parser.add_argument("--data", required=True, metavar="ROOT",
                        help="root with training/label_02 (or label_02/ and calib/ itself)")
    parser.add_argument("--detections", required=True, metavar="NAME",
                        help="detector name: reads detection/NAME_<Category>_<split>/")
    parser.add_argument("--detections-root", metavar="DIR", default=None,
                        help="folder holding detection/ (default ROOT)")
    parser.add_argument("--split", default="val", help="train, val, all or a split name (val)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_source_arguments(parser)
    parser.add_argument("--category", nargs="+", default=["Car"], choices=CATEGORIES,
                        metavar="CAT", help="Car, Pedestrian, Cyclist (default Car)")
    parser.add_argument("--json", metavar="OUT", help="write the statistics to this JSON file")
    parser.add_argument("--plot", metavar="PNG", help="PNG path (default: the JSON's, .png)")
    parser.add_argument("--reference", action="store_true",
                        help="compare with PointRCNN's KITTI statistics and the tolerances")
    parser.add_argument("--compare", metavar="JSON", default=None,
                        help="compare with another run's --json instead (same tolerances)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flowmot.detector import report
    from flowmot.detector.data import load_category
    from flowmot.detector.model import read_json_file
    from flowmot.detector.stats import match, statistics
    from flowmot.errors import InputError
    from flowmot.io import atomic_write_json, check_output_file

    plot = args.plot or (str(Path(args.json).with_suffix(".png")) if args.json else None)
    for path, flag in ((args.json, "--json"), (plot, "--plot")):
        if path:
            check_output_file(path, flag)  # before the work, not after
    other = None
    if args.compare:
        other = read_json_file(args.compare, "statistics")
        if not isinstance(other, dict):
            raise InputError("not a JSON object of statistics per category", args.compare)
    out = {}
    for category in args.category:
        boxes = load_category(args.data, category, args.split, args.detections,
                              args.detections_root)
        out[category] = statistics(match(boxes))
        if other is not None:
            if category not in other:
                raise InputError(f"has no {category} statistics", args.compare)
            report.check_statistics(other[category], out[category]["range_bins"], args.compare)
        print(report.format_table(out[category], category, reference=args.reference,
                                  compare=None if other is None else other[category],
                                  compare_name="PointRCNN" if other is None else "compare"),
              end="")
    if args.json:
        atomic_write_json(args.json, out, indent=1)
    if plot:
        report.plot(plot, out, title=f"{args.detections} on {args.data} ({args.split})")
        print(f"wrote {plot}")
    return 0
