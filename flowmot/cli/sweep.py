"""`flowmot sweep`: trackers against frame rate, traffic speed, frame drops and scene, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from flowmot.cli.args import frame_count, positive_float, positive_int, seed_int, sequence_count
from flowmot.cli.backend_args import add_backend_arguments, backend_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.choices import SCENARIO_NAMES, TRACKING_FLOWS, scenario_name
    from flowmot.track import TRACKERS

    parser.add_argument("--out", required=True, type=Path, help="sweep folder (resumes if present)")
    parser.add_argument(
        "--hz",
        nargs="+",
        type=positive_float,
        default=[10.0, 5.0, 2.5],
        help="frame rates to track at (the simulation runs at the first base rate)",
    )
    parser.add_argument(
        "--speed-scale", nargs="+", type=positive_float, default=[1.0, 1.5, 2.0],
        help="traffic speed scales"
    )
    parser.add_argument("--seeds", type=positive_int, default=3,
                        help="number of seeds per setting (3)")
    parser.add_argument("--seed-base", type=seed_int, default=0, metavar="N",
                        help="first seed (0): the seeds are N, N+1, ... N+seeds-1; they are "
                             "recorded in sweep.json")
    parser.add_argument(
        "--env",
        nargs="+",
        default=["highway"],
        type=scenario_name,
        choices=SCENARIO_NAMES,
        metavar="NAME",
        help="scenarios: %(choices)s (default highway)",
    )
    parser.add_argument(
        "--drop",
        nargs="+",
        default=["none"],
        help="frame-drop patterns: none, kitti0001 (4 consecutive frames "
        "missing, like KITTI 0001's 177-180), every7",
    )
    parser.add_argument("--tracker", nargs="+", default=["flowmot", "ab3dmot"],
                        choices=TRACKERS.names(), help="trackers")
    parser.add_argument(
        "--flow",
        nargs="+",
        default=["flownet3d", "nn", "oracle"],
        choices=TRACKING_FLOWS,
        metavar="FLOW",
        help="flow estimators for trackers that use flow: %(choices)s",
    )
    parser.add_argument("--sequences", type=sequence_count, default=2,
                        help="sequences per simulated root")
    parser.add_argument("--frames", type=frame_count, default=60,
                        help="frames per sequence (at 10 Hz)")
    parser.add_argument("--lidar", default="hdl64e", help="LiDAR preset")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from flowmot.experiments.plots import plot_sweep
    from flowmot.experiments.sweep import format_sweep_table, make_cells, run_sweep
    from flowmot.io import output_dir

    seeds = range(args.seed_base, args.seed_base + args.seeds)
    cells = make_cells(args.env, args.speed_scale, seeds, args.hz, args.drop, args.tracker,
                       args.flow)
    backend = backend_from_args(args)
    sim_flags = {"sequences": args.sequences, "frames": args.frames, "lidar": args.lidar, "hz": 10}
    with output_dir(args.out, "--out"):  # checked first; removed again if it stays empty
        rows = run_sweep(args.out, cells, sim_flags, backend=backend)
        plots = plot_sweep(rows, args.out)
    print(format_sweep_table(rows))
    print(
        f"\nwrote {args.out / 'sweep.csv'}, {args.out / 'sweep.json'} and "
        f"{len(plots)} plot(s) in {args.out}"
    )
    return 0
