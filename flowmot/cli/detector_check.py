"""``flowmot detector-check``: does a simulated detector track like real PointRCNN?

Replays the detector on a label root (no scans needed), tracks with AB3DMOT and with
FlowMOT on its constant-velocity fallback, evaluates, and prints the figures of each seed's
replay (mean ± spread) beside the real detections' on KITTI's ten training sequences
(docs/detector.md, "Does it track like PointRCNN").
"""

from __future__ import annotations

import argparse

CATEGORIES = ("Car", "Pedestrian", "Cyclist")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.args import seed_int
    from flowmot.detector import DEFAULT_DETECTOR

    parser.add_argument("--data", required=True, metavar="LABELS",
                        help="label root: training/label_02 (or label_02/ and calib/ itself)")
    parser.add_argument("--detector", default=DEFAULT_DETECTOR, metavar="PRESET|FILE",
                        help=f"detector preset or model JSON (default {DEFAULT_DETECTOR})")
    parser.add_argument("--seeds", type=seed_int, nargs="+", default=[0, 1, 2], metavar="S",
                        help="one replay per seed (default 0 1 2)")
    parser.add_argument("--category", nargs="+", default=list(CATEGORIES), choices=CATEGORIES,
                        metavar="CAT", help="classes tracked (default all three)")
    parser.add_argument("--split", default="all", help="train, val, all or a split name (all)")
    parser.add_argument("--work", metavar="DIR", default=None,
                        help="keep replays and results here (default: a temporary folder)")
    parser.add_argument("--json", metavar="OUT", help="write per-seed figures to this JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from flowmot.detector import detector_name
    from flowmot.experiments.detector_check import CheckConfig, detector_check, format_check
    from flowmot.io import atomic_write_json, check_output_dir, check_output_file

    if args.json:
        check_output_file(args.json, "--json")
    if args.work:
        check_output_dir(args.work, "--work")
    config = CheckConfig(detector=args.detector, seeds=tuple(dict.fromkeys(args.seeds)),
                         categories=tuple(args.category), split=args.split)
    per_seed = detector_check(args.data, config, work=args.work, progress=not args.no_progress)
    print(format_check(per_seed, detector_name(args.detector)), end="")
    if args.json:
        atomic_write_json(args.json, [{f"{c} {iou} {t}": v for (c, iou, t), v in r.items()}
                                      for r in per_seed], indent=1)
    return 0
