"""`flowmot evaluate`: AB3DMOT-compatible 3D MOT metrics of tracking results on a KITTI root.

Prints a table like the paper's (percentages), writes a summary text and a
PNG of MOTA and sMOTA against recall (``--out``, default ``RESULTS/eval``)
and, with ``--json``, the numbers as fractions (docs/architecture.md). When the results
were produced on down-sampled frames (``flowmot track --hz``), only the kept
frames are scored: the kept frames come from ``RESULTS/run.json`` or
``--frames-every K``.

By default the numbers are those of AB3DMOT's evaluation script, artefacts
included (``--protocol script``); ``--protocol corrected`` or the per-artefact
options (``--score-average``, ``--iou-frame``, ``--sweep-state``,
``--frame-set``) give the corrected variant (docs/evaluation.md). Values are
checked in ``run`` so that a wrong one is a one-line error listing the valid ones.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flowmot.cli.args import finite_float, positive_int

CATEGORY_CHOICES = ("Car", "Pedestrian", "Cyclist", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, metavar="ROOT", help="KITTI-layout root")
    parser.add_argument("--results", required=True, metavar="RESULTS",
                        help="results folder (holds data/SSSS.txt)")
    parser.add_argument("--split", default="val", help="train, val, all, or a split file name")
    parser.add_argument("--category", nargs="+", default=["Car"], metavar="CAT",
                        help="Car, Pedestrian, Cyclist, or all (default Car)")
    parser.add_argument("--iou", type=finite_float(0.0, 1.0, lo_open=True), default=None,
                        help="IoU threshold in (0, 1] (default 0.25 for 3D, 0.5 for 2D)")
    parser.add_argument("--metric", choices=("3d", "2d"), default="3d",
                        help="similarity: 3D box IoU (default) or 2D image-box IoU")
    parser.add_argument("--iou-2d", dest="metric", action="store_const", const="2d",
                        help="shorthand for --metric 2d")
    parser.add_argument("--json", metavar="OUT", help="write the numbers to this JSON file")
    parser.add_argument("--out", metavar="DIR",
                        help="folder for summary text and PNG (default RESULTS/eval)")
    parser.add_argument("--frames-every", type=positive_int, metavar="K", default=None,
                        help="score only frames with id %% K == 0 (overrides run.json)")
    parser.add_argument("--allow-missing-scores", action="store_true",
                        help="accept 17-column results (no score): every score taken as 1")
    parser.add_argument("--person-neighbour", action="store_true",
                        help="treat KITTI 'Person' as Pedestrian's neighbour class "
                             "(the original drops those rows)")
    parser.add_argument("--protocol", default="script", metavar="{script,corrected}",
                        help="AB3DMOT's evaluation script exactly (default, the published "
                             "numbers) or the corrected variant; the options below override "
                             "one aspect each")
    parser.add_argument("--score-average", default=None, metavar="{script,once}",
                        help="script: every pass re-averages the last pass's track means, "
                             "round-off included; once: each track's mean computed once")
    parser.add_argument("--iou-frame", default=None, metavar="{camera,lidar}",
                        help="3D IoU of the boxes as written (camera frame, the script's) "
                             "or in the LiDAR frame after calibration")
    parser.add_argument("--sweep-state", default=None, metavar="{script,fresh}",
                        help="script: matched flags carry over between passes and the best "
                             "threshold is picked as the script does; fresh: every pass anew")
    parser.add_argument("--frame-set", default=None, metavar="{sequence,kept}",
                        help="with kept frames (5 Hz): every frame of the sequence counts, "
                             "ground truth from the kept ones (the script's), or kept only")
    parser.add_argument("--no-hota", action="store_true", help="skip HOTA")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")


def run(args: argparse.Namespace) -> int:
    from flowmot.errors import InputError
    from flowmot.evaluate import report
    from flowmot.evaluate.kitti_adapter import IgnoreRules
    from flowmot.evaluate.kitti_eval import evaluate_kitti
    from flowmot.evaluate.metrics import STATUS_OK
    from flowmot.evaluate.protocol import Protocol
    from flowmot.io import check_output_dir, check_output_file

    protocol = Protocol.preset(args.protocol, score_average=args.score_average,
                               iou_frame=args.iou_frame, sweep_state=args.sweep_state,
                               frame_set=args.frame_set)
    # output places first: a read-only or full place fails in a line, before the evaluation
    out = Path(args.out) if args.out else Path(args.results) / "eval"
    check_output_dir(out, "--out" if args.out else "--out (default RESULTS/eval)")
    if args.json:
        check_output_file(args.json, "--json")
    run_result = evaluate_kitti(
        args.data, args.results, split=args.split, categories=args.category,
        iou_threshold=args.iou, metric=args.metric, frames_every=args.frames_every,
        allow_missing_scores=args.allow_missing_scores,
        rules=IgnoreRules(person_is_neighbour=args.person_neighbour),
        with_hota=not args.no_hota, protocol=protocol,
    )
    evaluated, notes = run_result.results, run_result.notes
    print(report.format_table(evaluated), end="")
    for res in evaluated:
        if res.status != STATUS_OK:
            print(f"{res.category}: {res.status} in the evaluated frames", file=sys.stderr)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)

    iou = evaluated[0].iou_threshold
    tag = f"{args.metric}_iou{iou:g}"
    report.write_text(out / f"summary_{tag}.txt", report.format_summary(evaluated, notes))
    if not args.no_plot:
        report.plot_curves(out / f"curves_{tag}.png", evaluated)
    if args.json:
        report.write_json(args.json, evaluated)
    if not any(r.status == STATUS_OK for r in evaluated):
        reasons = "; ".join(f"{r.category}: {r.status}" for r in evaluated)
        raise InputError(f"the results could not be evaluated ({reasons})", args.results)
    return 0
