"""`flowmot track`: run a registered tracker over a KITTI-layout root, online, frame by frame.

Parses the flags into a :class:`flowmot.pipeline.TrackConfig` (whose fields make them,
``flowmot.config``) and calls
:func:`flowmot.pipeline.track_root`, which writes ``RESULTS/data/SSSS.txt`` (KITTI
tracking format, 18 columns with the score) and ``RESULTS/run.json``; see
``docs/tracking.md``. Tracker and flow choices come from the registries
(``flowmot.track.TRACKERS``, ``flowmot.flow.estimators.ESTIMATORS``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: A fallback share of FlowMOT's motion predictions above this is printed.
FALLBACK_WARN_SHARE = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.config import add_arguments as add_config_arguments
    from flowmot.pipeline import TrackConfig

    parser.add_argument("--data", required=True, type=Path, help="KITTI-layout root")
    parser.add_argument("--out", required=True, type=Path, help="results folder (RESULTS)")
    add_config_arguments(parser, TrackConfig)


def run(args: argparse.Namespace) -> int:
    from flowmot.config import from_args
    from flowmot.pipeline import TrackConfig, track_root

    done = track_root(args.data, args.out, from_args(TrackConfig, args))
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
