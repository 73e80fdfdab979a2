"""``flowmot fit-detector``: fit the stateful detector model to a root's own detections.

Writes a model JSON (docs/detector.md) that ``flowmot simulate --detector FILE`` and
``flowmot detect --detector FILE`` accept, so the simulator errs like *your* detector.
"""

from __future__ import annotations

import argparse

CATEGORIES = ("Car", "Pedestrian", "Cyclist")
MIN_LABELS = 20  # fewer labelled objects of a category cannot pin its parameters down


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.detector_stats import add_source_arguments

    add_source_arguments(parser)
    parser.add_argument("--category", nargs="+", default=list(CATEGORIES), choices=CATEGORIES,
                        metavar="CAT", help="categories to fit (default all three)")
    parser.add_argument("--out", required=True, metavar="MODEL.json", help="model file")
    parser.add_argument("--name", default=None,
                        help="model name (detection folders are NAME_<Category>_<split>; "
                             "default: the file's stem)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flowmot.detector.data import load_category
    from flowmot.detector.fit import fit_model
    from flowmot.detector.model import model_from_dict, write_model
    from flowmot.detector.stats import match
    from flowmot.errors import InputError
    from flowmot.io import check_output_file

    if not args.out.endswith(".json"):
        raise InputError(f"--out must end in .json, got {args.out!r}")
    check_output_file(args.out, "--out")
    name = args.name or Path(args.out).stem
    matches = {}
    for category in args.category:
        m = match(load_category(args.data, category, args.split, args.detections,
                                args.detections_root))
        if len(m.det) < MIN_LABELS or (m.det >= 0).sum() < 2:
            print(f"skipping {category}: {len(m.det)} labels, {(m.det >= 0).sum()} TP "
                  f"(need {MIN_LABELS} labels)")
            continue
        matches[category] = m
    if not matches:
        raise InputError(f"no category has {MIN_LABELS} labels and 2 true positives in the "
                         f"{args.split!r} split", args.data)
    model = fit_model(matches, name)
    model_from_dict(model.as_dict(), args.out)  # the file must load back: check before writing
    write_model(args.out, model)
    print(f"wrote {args.out} ({', '.join(matches)})")
    return 0
