"""`flowmot track`: run a registered tracker over a KITTI-layout root, online, frame by frame.

Parses the flags into a :class:`flowmot.pipeline.TrackConfig` and calls
:func:`flowmot.pipeline.track_root`, which writes ``RESULTS/data/SSSS.txt`` (KITTI
tracking format, 18 columns with the score) and ``RESULTS/run.json``; see
``docs/tracking.md``. Tracker and flow choices come from the registries
(``flowmot.track.TRACKERS``, ``flowmot.flow.estimators.ESTIMATORS``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.cli.choices import TRACKING_FLOWS
    from flowmot.track import TRACKERS

    parser.add_argument("--data", required=True, type=Path, help="KITTI-layout root")
    parser.add_argument("--out", required=True, type=Path, help="results folder (RESULTS)")
    parser.add_argument("--split", default="val", help="train | val | all (default val)")
    parser.add_argument("--tracker", default="flowmot", choices=TRACKERS.names(),
                        help="ab3dmot-dt: AB3DMOT told the frame step (not in the original)")
    parser.add_argument("--flow", default="flownet3d", choices=TRACKING_FLOWS, metavar="FLOW",
                        help="scene-flow estimator for trackers that use flow: %(choices)s "
                             "(default flownet3d); oracle uses label_02 + oxts")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="FlowNet3D checkpoint (default: the shipped one)")
    parser.add_argument("--device", default="cpu", help="torch device for FlowNet3D")
    parser.add_argument("--category", default="Car", help="Car | Pedestrian | Cyclist")
    parser.add_argument("--detections", default=None,
                        help="detection folder under ROOT/detection (default: the one "
                             "named *_<category>_<split>, else per sequence the one "
                             "*_<category>_* folder holding it)")
    parser.add_argument("--hz", type=float, default=10.0,
                        help="frame rate to track at (10 Hz data: 10, 5, 2.5, ...)")
    parser.add_argument("--drop-frames", default="",
                        help="comma-separated frame ids to drop from every sequence "
                             "(simulated sensor drop-outs; applied after --hz)")
    parser.add_argument("--fov-margin", type=float, default=None,
                        help="degrees added to each side of the camera field of view "
                             "(default: flowmot.preprocess's)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="scene-flow cache folder (default ROOT/cache/scene_flow)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_frame_list(text: str) -> list[int]:
    """``"177,178, 179"`` -> ``[177, 178, 179]``.

    Raises:
        InputError: an entry is not a non-negative integer.
    """
    from flowmot.errors import InputError

    frames = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        if not token.isdigit():
            raise InputError(f"--drop-frames: {token!r} is not a frame number")
        frames.append(int(token))
    return sorted(set(frames))


def run(args: argparse.Namespace) -> int:
    from flowmot import preprocess
    from flowmot.pipeline import TrackConfig, track_root

    config = TrackConfig(
        tracker=args.tracker, flow=args.flow, category=args.category, hz=args.hz,
        drop_frames=tuple(parse_frame_list(args.drop_frames)),
        fov_margin_deg=(preprocess.DEFAULT_FOV_MARGIN_DEG if args.fov_margin is None
                        else args.fov_margin),
        checkpoint=args.checkpoint, device=args.device,
    )
    done = track_root(args.data, args.out, config, split=args.split,
                      detections=args.detections, cache=args.cache,
                      use_cache=not args.no_cache, progress=not args.quiet)
    timing = done.record["timing"]
    print(f"flowmot track: {len(done.rows)} sequences, {timing['frames']} frames -> "
          f"{args.out / 'data'}; tracker {timing['tracker_ms_per_frame']:.2f} ms/frame, "
          f"flow {timing['flow_s']:.1f} s ({timing['flow_pairs_computed']} computed, "
          f"{timing['flow_pairs_cached']} cached)")
    return 0
