"""`flowmot sweep`: trackers against frame rate, traffic speed, frame drops and scene, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from flowmot.cli.args import frame_count, positive_float, positive_int, seed_int, sequence_count
from flowmot.cli.backend_args import add_backend_arguments, backend_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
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
        help="environments (highway merge roundabout intersection two-way)",
    )
    parser.add_argument(
        "--drop",
        nargs="+",
        default=["none"],
        help="frame-drop patterns: none, kitti0001 (4 consecutive frames "
        "missing, like KITTI 0001's 177-180), every7",
    )
    parser.add_argument("--tracker", nargs="+", default=["flowmot", "ab3dmot"], help="trackers")
    parser.add_argument(
        "--flow",
        nargs="+",
        default=["flownet3d", "nn", "oracle"],
        help="flow estimators for FlowMOT",
    )
    parser.add_argument("--sequences", type=sequence_count, default=2,
                        help="sequences per simulated root")
    parser.add_argument("--frames", type=frame_count, default=60,
                        help="frames per sequence (at 10 Hz)")
    parser.add_argument("--lidar", default="hdl64e", help="LiDAR preset")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from flowmot.experiments.plots import plot_sweep
    from flowmot.experiments.sweep import make_cells, run_sweep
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


def format_sweep_table(rows: list[dict]) -> str:
    """A people table: mean over seeds, percentages for rates."""
    from collections import defaultdict

    import numpy as np

    from flowmot.experiments.plots import method_name

    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        key = (row["env"], row["speed_scale"], row["hz"], row["drop"], method_name(row))
        groups[key].append(row)
    header = (
        f"{'env':<12} {'speed':>5} {'Hz':>5} {'drop':<10} {'method':<20} "
        f"{'sAMOTA':>7} {'MOTA':>7} {'IDS':>6} {'FRAG':>6} seeds"
    )
    lines = [header, "-" * len(header)]

    def mean(group: list[dict], metric: str) -> float:
        values = [r[metric] for r in group if r.get(metric) is not None]
        return float(np.mean(values)) if values else float("nan")

    for key in sorted(groups):
        g = groups[key]

        lines.append(
            f"{key[0]:<12} {key[1]:>5g} {key[2]:>5g} {key[3]:<10} {key[4]:<20} "
            f"{100 * mean(g, 'sAMOTA'):7.2f} {100 * mean(g, 'MOTA'):7.2f} "
            f"{mean(g, 'IDS'):6.1f} {mean(g, 'FRAG'):6.1f} {len(g)}"
        )
    return "\n".join(lines)
