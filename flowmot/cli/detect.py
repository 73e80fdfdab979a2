"""``flowmot detect``: replay a simulated detector on an existing root's labels.

Works on any root with labels and calib, a real KITTI one without LiDAR included:
visibility comes from the labels' occluded / truncated fields and range. Detections go to
``OUT/detection/NAME_<Category>_<split>/SSSS.txt`` (AB3DMOT format, camera view), OUT
defaulting to the root; a read-only label root is replayed into a folder of its own. A
detection folder that this command did not write (a simulated root's own) is never
replaced.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.args import seed_int
    from flowmot.detector import DEFAULT_DETECTOR

    parser.add_argument("--data", required=True, metavar="ROOT",
                        help="root with training/label_02 (or label_02/ and calib/ itself)")
    parser.add_argument("--detector", default=DEFAULT_DETECTOR, metavar="PRESET|FILE",
                        help=f"detector preset or model JSON (default {DEFAULT_DETECTOR}; "
                             "presets: flowmot.detector.DETECTORS with replays_labels)")
    parser.add_argument("--name", default=None,
                        help="detection folder name prefix (default: the detector's name)")
    parser.add_argument("--split", default="all", help="train, val, all or a split name (all)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="folder that receives detection/ (default ROOT)")
    parser.add_argument("--seed", type=seed_int, default=0, help="random seed (0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from flowmot.detector import detector_name
    from flowmot.detector.data import replay_root
    from flowmot.errors import InputError
    from flowmot.io import check_output_dir

    name = args.name or detector_name(args.detector)
    if not name or "/" in name or "_" in name:
        raise InputError(f"--name must be non-empty without '/' or '_', got {name!r}")
    out = args.out or args.data
    check_output_dir(out, "--out")
    written = replay_root(args.data, args.detector, name, args.split, out, seed=args.seed,
                          progress=not args.no_progress)
    if written.missing:
        print(f"flowmot detect: note: the model has no {', '.join(written.missing)} parameters: "
              f"no detections of {'that category' if len(written.missing) == 1 else 'those'}",
              file=sys.stderr)
    print(f"wrote detections {name}_{{{','.join(written.categories)}}}_{args.split} for "
          f"{len(written.sequences)} sequences under {out}/detection")
    return 0
