"""`flowmot demo`: simulate, track with FlowMOT and AB3DMOT at 10 and 5 Hz, evaluate, draw."""

from __future__ import annotations

import argparse
from pathlib import Path

from flowmot.cli.args import frame_count, seed_int, sequence_count


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.choices import TRACKING_FLOWS

    parser.add_argument(
        "--out",
        type=Path,
        default=Path("flowmot-demo"),
        help="output folder (a fresh run-N subfolder if it is not empty)",
    )
    parser.add_argument("--env", default="highway", help="environment to simulate")
    parser.add_argument("--sequences", type=sequence_count, default=2, help="simulated sequences")
    parser.add_argument("--frames", type=frame_count, default=40, 
                        help="frames per sequence at 10 Hz")
    parser.add_argument("--lidar", default="hdl64e", help="LiDAR preset")
    parser.add_argument(
        "--flow",
        default="flownet3d",
        choices=TRACKING_FLOWS,
        metavar="FLOW",
        help="FlowMOT's scene-flow estimator: %(choices)s (default flownet3d)",
    )
    parser.add_argument("--seed", type=seed_int, default=0)
    parser.add_argument("--rerun", action="store_true",
                        help="also write a Rerun recording, DIR/recording.rrd (flowmot view; "
                             'needs pip install -e ".[viz]")')


def run(args: argparse.Namespace) -> int:
    import time

    from flowmot.experiments.demo import DemoConfig, format_table, run_demo
    from flowmot.io import check_output_dir

    check_output_dir(args.out, "--out")
    if args.rerun:
        from flowmot.view import require_rerun

        require_rerun()  # before the long run, not after it

    config = DemoConfig(
        env=args.env,
        sequences=args.sequences,
        frames=args.frames,
        lidar=args.lidar,
        flow=args.flow,
        seed=args.seed,
        rerun=args.rerun,
    )
    start = time.perf_counter()
    run_dir, table = run_demo(args.out, config)
    print()
    print(format_table(table, config))
    print(f"\npictures: {run_dir / 'pictures'}  (PNG frames and an animated GIF)")
    if args.rerun:
        print(f"recording: {run_dir / 'recording.rrd'}  (open it with: rerun "
              f"{run_dir / 'recording.rrd'})")
    print(f"everything in {run_dir}  ({time.perf_counter() - start:.0f} s)")
    return 0
