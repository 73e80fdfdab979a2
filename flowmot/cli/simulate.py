"""``flowmot simulate``: highway-env traffic + ray-cast LiDAR -> a KITTI-layout root.

Writes velodyne scans, calib, labels (camera view), oxts, scene-flow pairs,
simulated detections and train/val splits (docs/simulation.md). Re-running
the same command skips finished sequences; same flags and seed give the same
bytes. With ``--replay KITTI_ROOT`` the traffic is a real sequence's labelled objects
(docs/replay.md).
"""

from __future__ import annotations

import argparse
import shlex

from flowmot.cli.args import (
    fraction,
    frame_count,
    non_negative_float,
    positive_float,
    seed_int,
    sequence_count,
)
from flowmot.cli.backend_args import add_backend_arguments, backend_from_args
from flowmot.cli.choices import SCENARIO_NAMES, scenario_name


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="ROOT", help="output dataset folder")
    parser.add_argument("--env", default="highway", metavar="NAME", type=scenario_name,
                        choices=SCENARIO_NAMES, help="scenario: %(choices)s (default highway)")
    parser.add_argument("--sequences", nargs="+", default=None, metavar="N|ID",
                        help="number of sequences (4); with --replay: the ids to replay "
                             "(default: every labelled sequence of --split)")
    parser.add_argument("--frames", type=frame_count, default=100, help="frames per sequence (100)")
    parser.add_argument("--hz", type=positive_float, default=10.0,
                        help="frame rate in Hz (10); the traffic simulation runs at the smallest "
                             "integer multiple of it that is >= 10 Hz")
    parser.add_argument("--speed-scale", type=positive_float, default=1.0,
                        help="multiplies traffic target speeds and lane speed limits (1.0)")
    parser.add_argument("--lidar", default="hdl64e", help="lidar_sim preset (hdl64e)")
    from flowmot.detector import DEFAULT_DETECTOR, DETECTORS

    parser.add_argument("--detector", default=DEFAULT_DETECTOR, metavar="PRESET|FILE",
                        help=f"simulated detector: a preset ({', '.join(DETECTORS.names())}; "
                             f"default {DEFAULT_DETECTOR}) or a model JSON from fit-detector")
    parser.add_argument("--seed", type=seed_int, default=0, help="master random seed (0)")
    parser.add_argument("--val-fraction", type=fraction, default=0.5,
                        help="share of sequences in the val split (0.5)")
    parser.add_argument("--ego-speed", type=non_negative_float, default=None, metavar="M/S",
                        help="ego target speed in m/s (default: the scenario's, times "
                             "--speed-scale); the IDM ego keeps to the lanes' speed limits, "
                             "which --speed-scale scales")
    parser.add_argument("--parked-density", type=fraction, default=None, metavar="FRACTION",
                        help="share of roadside parking slots holding a parked car "
                             "(default 0.35; 0 for none)")
    parser.add_argument("--replay", metavar="KITTI_ROOT", default=None,
                        help="replay a KITTI tracking root's labelled objects (label_02, "
                             "calib, oxts if any; never written) instead of highway-env")
    parser.add_argument("--split", default="all",
                        help="with --replay: the sequences of this split (train, val, all; "
                             "default all)")
    parser.add_argument("--replay-world", default="roadside", choices=("roadside", "flat"),
                        help="with --replay: sidewalks, poles, trees and hedges along the ego "
                             "path (roadside, default) or a bare flat ground (flat)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from flowmot.datasets import SimulationSettings, simulate_dataset
    from flowmot.detector import pin_model_file
    from flowmot.io import check_output_dir

    check_output_dir(args.out, "--out")
    if args.replay is not None:
        return _replay(args)
    args.sequences = _sequence_count(args.sequences)

    env_config = {}
    if args.ego_speed is not None:
        env_config["ego_speed"] = args.ego_speed
    if args.parked_density is not None:
        env_config["parked_density"] = args.parked_density
    settings = SimulationSettings(
        env=args.env, sequences=args.sequences, frames=args.frames, hz=args.hz,
        speed_scale=args.speed_scale, lidar=args.lidar, detector=pin_model_file(args.detector),
        seed=args.seed, val_fraction=args.val_fraction, env_config=env_config,
    )
    command = canonical_command(args)
    sequences = simulate_dataset(args.out, settings, command=command,
                                 show_progress=not args.no_progress,
                                 backend=backend_from_args(args))
    print(f"wrote {len(sequences)} sequences x {args.frames} frames to {args.out}")
    return 0


def _sequence_count(values: list[str] | None) -> int:
    from flowmot.errors import InputError

    if values is None:
        return 4
    if len(values) != 1:
        raise InputError("--sequences takes one count without --replay (ids only with it)")
    try:
        return sequence_count(values[0])
    except argparse.ArgumentTypeError as error:
        raise InputError(f"--sequences: {error}") from None


def _replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flowmot.datasets.replay import ReplaySettings, replay_dataset
    from flowmot.detector import pin_model_file
    from flowmot.detector.data import root_sequences
    from flowmot.kitti import normalise_sequence

    source = Path(args.replay).resolve()
    ids = ([normalise_sequence(s) for s in args.sequences] if args.sequences
           else root_sequences(source, args.split))
    settings = ReplaySettings(source=str(source), sequences=tuple(ids), lidar=args.lidar,
                              detector=pin_model_file(args.detector), seed=args.seed,
                              world=args.replay_world)
    command = (f"flowmot simulate --replay {shlex.quote(str(source))} --out ROOT --sequences "
               f"{' '.join(ids)} --lidar {args.lidar} --detector {shlex.quote(args.detector)} "
               f"--seed {args.seed} --replay-world {args.replay_world}")
    records = replay_dataset(args.out, settings, show_progress=not args.no_progress,
                             command=command)
    frames = sum(r["frames"] for r in records)
    print(f"replayed {len(records)} sequences ({frames} frames) of {source} to {args.out}")
    return 0


def canonical_command(args: argparse.Namespace) -> str:
    """The command with every flag that shapes the output, in a fixed order, for the README.

    ``--out`` is written as ``ROOT`` (the folder holding the README), and
    ``--workers``/``--backend``/``--address``/``--no-progress`` change nothing on disk, so the same
    settings give the same bytes wherever and however they are run.
    """
    flags = [("--out", "ROOT"), ("--env", args.env), ("--sequences", args.sequences),
             ("--frames", args.frames), ("--hz", args.hz), ("--speed-scale", args.speed_scale),
             ("--lidar", args.lidar), ("--detector", args.detector), ("--seed", args.seed),
             ("--val-fraction", args.val_fraction)]
    flags += [(k, v) for k, v in (("--ego-speed", args.ego_speed),
                                  ("--parked-density", args.parked_density)) if v is not None]
    return "flowmot simulate " + " ".join(f"{k} {shlex.quote(str(v))}" for k, v in flags)
