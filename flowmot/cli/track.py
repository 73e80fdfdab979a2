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

from flowmot.cli.args import finite_float, positive_float

#: A fallback share of FlowMOT's motion predictions above this is printed.
FALLBACK_WARN_SHARE = 0.05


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
    parser.add_argument("--device", default="auto",
                        help="torch device for FlowNet3D (auto: CUDA when present)")
    parser.add_argument("--category", default="Car", help="Car | Pedestrian | Cyclist")
    parser.add_argument("--detections", default=None,
                        help="detection folder under ROOT/detection (default: the one "
                             "named *_<category>_<split>, else per sequence the one "
                             "*_<category>_* folder holding it)")
    parser.add_argument("--hz", type=positive_float, default=10.0,
                        help="frame rate to track at (10 Hz data: 10, 5, 2.5, ...)")
    parser.add_argument("--drop-frames", default="",
                        help="comma-separated frame ids to drop from every sequence "
                             "(simulated sensor drop-outs; applied after --hz)")
    parser.add_argument("--fov-margin", type=finite_float(0.0, 180.0), default=None,
                        help="degrees added to each side of the camera field of view, "
                             "0..180 (default: flowmot.preprocess's)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="scene-flow cache folder (default ROOT/cache/scene_flow)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--allow-missing-lidar", action="store_true",
                        help="FlowMOT: go on when kept frames have no usable scan (missing "
                             "or 0-byte .bin, or the previous frame's scan repeated); those "
                             "frames predict every tracklet from the fallback")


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
                      use_cache=not args.no_cache, progress=not args.quiet,
                      allow_missing_lidar=args.allow_missing_lidar)
    timing = done.record["timing"]
    print(f"flowmot track: {len(done.rows)} sequences, {timing['frames']} frames -> "
          f"{args.out / 'data'}; tracker {timing['tracker_ms_per_frame']:.2f} ms/frame, "
          f"flow {timing['flow_s']:.1f} s ({timing['flow_pairs_computed']} computed, "
          f"{timing['flow_pairs_cached']} cached)")
    _report_fallback(done.record["sequences"])
    return 0


def _report_fallback(sequences: dict) -> None:
    """Print FlowMOT's fallback share (predictions made without flow) when above a few %."""
    import warnings

    from flowmot.errors import FlowMOTWarning

    by_flow = sum(s.get("predictions_from_flow", 0) for s in sequences.values())
    by_fallback = sum(s.get("predictions_by_fallback", 0) for s in sequences.values())
    missing = sum(len(s.get("missing_velodyne", [])) for s in sequences.values())
    total = by_flow + by_fallback
    if total and by_fallback / total > FALLBACK_WARN_SHARE:
        warnings.warn(f"{by_fallback} of {total} motion predictions "
                      f"({100 * by_fallback / total:.1f}%) came from the fallback, not from "
                      f"scene flow ({missing} kept frames without a usable scan; the rest: "
                      "too few flow points in the box); see run.json", FlowMOTWarning,
                      stacklevel=2)
