"""`flowmot demo`: simulate, track with FlowMOT and AB3DMOT at 10 and 5 Hz, evaluate, draw.

The flags besides ``--out`` are :class:`flowmot.experiments.demo.DemoConfig`'s fields
(``flowmot.config``)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.config import add_arguments as add_config_arguments
    from flowmot.experiments.demo import DemoConfig

    parser.add_argument(
        "--out",
        type=Path,
        default=Path("flowmot-demo"),
        help="output folder (a fresh run-N subfolder if it is not empty)",
    )
    add_config_arguments(parser, DemoConfig)


def run(args: argparse.Namespace) -> int:
    import time

    from flowmot.config import from_args
    from flowmot.experiments.demo import DemoConfig, format_table, run_demo
    from flowmot.io import check_output_dir

    check_output_dir(args.out, "--out")
    config = from_args(DemoConfig, args)
    if config.rerun:
        from flowmot.view import require_rerun

        require_rerun()  # before the long run, not after it
    start = time.perf_counter()
    run_dir, table = run_demo(args.out, config)
    print()
    print(format_table(table, config))
    print(f"\npictures: {run_dir / 'pictures'}  (PNG frames and an animated GIF)")
    if config.rerun:
        print(f"recording: {run_dir / 'recording.rrd'}  (open it with: rerun "
              f"{run_dir / 'recording.rrd'})")
    print(f"everything in {run_dir}  ({time.perf_counter() - start:.0f} s)")
    return 0
