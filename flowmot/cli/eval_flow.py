"""`flowmot eval-flow`: scene-flow metrics of an estimator.

On a root with ``scene_flow/`` truth: EPE3D, Acc3DS, Acc3DR, Outliers (all/moving/static),
Argoverse 2's three-way and bucketed EPE, and the identity test. On a KITTI raw drive
(``velodyne_points/data/*.bin``, no truth): the label-free checks of
``flowmot.flow.realcheck`` (agreement with the registered ego motion, identity test).
"""

from __future__ import annotations

import argparse

from flowmot.cli.args import non_negative_int, positive_int, seed_int, thread_count
from flowmot.preprocess import FLOW_SAMPLE_POINTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.choices import EVALUATED_FLOWS, evaluated_flow

    parser.add_argument("--data", required=True,
                        help="root holding scene_flow/ (and splits/), or a KITTI raw drive "
                        "folder (velodyne_points/data/*.bin) for the label-free checks")
    parser.add_argument("--split", default="val")
    parser.add_argument("--estimator", default="flownet3d", type=evaluated_flow,
                        choices=EVALUATED_FLOWS, metavar="ESTIMATOR",
                        help="%(choices)s (default flownet3d); truth: the simulator's exact "
                             "flow")
    parser.add_argument("--checkpoint", help="FlowNet3D checkpoint (default: the shipped one)")
    parser.add_argument("--json", help="write the metrics to this JSON file")
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                        help="FlowNet3D's torch device (auto: CUDA when present)")
    parser.add_argument("--n-points", type=positive_int, default=FLOW_SAMPLE_POINTS,
                        help=f"FlowNet3D: points sampled per frame (default "
                             f"{FLOW_SAMPLE_POINTS}, as FlowMOT)")
    parser.add_argument("--seed", type=seed_int, default=0, help="FlowNet3D sampling seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--max-pairs", type=non_negative_int, default=0,
                        help="0: all pairs of the split")
    parser.add_argument("--threads", type=thread_count, default=0,
                        help="torch CPU threads (0: default)")


def run(args: argparse.Namespace) -> int:
    import torch

    from flowmot.flow.estimators import make_estimator
    from flowmot.flow.evaluate import evaluate_estimator, format_table
    from flowmot.io import atomic_write_json, check_output_file

    if args.json:
        check_output_file(args.json, "--json")  # before minutes of evaluation, not after
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from flowmot.kitti.raw import RawDrive, is_raw_drive

    est = make_estimator(args.estimator, args.checkpoint, device=args.device,
                         n_points=args.n_points, seed=args.seed)
    if is_raw_drive(args.data):
        from flowmot.flow.realcheck import evaluate_label_free, format_label_free

        res = evaluate_label_free(est, RawDrive(args.data), max_pairs=args.max_pairs,
                                  progress=not args.no_progress)
        print(f"{res['pairs']} consecutive pairs of the raw drive {args.data} (no flow truth: "
              f"agreement with the registered ego motion); {res['seconds_per_pair']:.3f} s "
              "per pair")
        print(format_label_free([res]))
        if args.json:
            atomic_write_json(args.json, res)
        return 0
    res = evaluate_estimator(
        est, args.data, args.split, max_pairs=args.max_pairs, progress=not args.no_progress
    )
    print(f"{res['pairs']} pairs of split '{args.split}' in {args.data}; "
          f"{res['seconds_per_pair']:.3f} s per pair")
    print(format_table([res]))
    if args.json:
        atomic_write_json(args.json, res)
    return 0
