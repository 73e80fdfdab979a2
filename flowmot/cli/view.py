"""`flowmot view`: record a sequence's scans, flow, truth, detections and tracks for Rerun.

Parses the flags, then :func:`flowmot.view.open_scene` checks the input and
:func:`flowmot.view.record.record_scene` writes the recording; see ``docs/viewer.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flowmot.cli.args import int_range, positive_int

_COLOURS = ("height", "intensity", "ground", "flow")  # flowmot.view.COLOUR_MODES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="KITTI-layout root")
    parser.add_argument("--results", type=Path, action="append", default=[],
                        metavar="RESULTS",
                        help="a flowmot track output folder (RESULTS/data/SSSS.txt); repeat "
                             "for several")
    parser.add_argument("--sequence", default=None,
                        help="sequence id (default: the first every --results folder holds)")
    parser.add_argument("--frames", default=None, metavar="A:B",
                        help="frames A..B-1 (default all; A: and :B leave an end open)")
    parser.add_argument("--detections", default=None,
                        help="detection folder under ROOT/detection (default: the one the "
                             "results' run.json names, else the only one holding the "
                             "sequence)")
    parser.add_argument("--flow", default="auto", metavar="ESTIMATOR|cache",
                        help="flow arrows: auto (the flow cache the results used, if any), "
                             "cache, none, or a flow estimator to compute them with")
    parser.add_argument("--colour", default="height", choices=_COLOURS,
                        help="scan colouring: %(choices)s (default height)")
    parser.add_argument("--max-points", type=positive_int, default=None,
                        help="keep at most this many scan points a frame (default all)")
    parser.add_argument("--max-arrows", type=int_range(0), default=1500,
                        help="flow arrows a frame (default 1500)")
    parser.add_argument("--every", type=positive_int, default=1,
                        help="record every N-th frame of the range (default 1)")
    parser.add_argument("--trail", type=int_range(2, 10000), default=20,
                        help="past centres in each tracklet's trail, frames (default 20)")
    parser.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                        help="write the recording to this file (headless)")
    parser.add_argument("--spawn", action="store_true",
                        help="open the Rerun viewer (the default without --save)")
    parser.add_argument("--png", type=Path, default=None, metavar="FILE.png",
                        help="also draw a bird's-eye picture of the range's last frame")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from flowmot.io import check_output_file
    from flowmot.view import ViewOptions, open_scene, require_rerun

    require_rerun()  # one line naming the pip command, before rerun is imported
    from flowmot.view.record import check_save_path, record_scene

    if args.save is not None:
        check_save_path(args.save)
    if args.png is not None:
        check_output_file(args.png, "--png")
    options = ViewOptions(colour=args.colour, max_points=args.max_points,
                          max_arrows=args.max_arrows, every=args.every, trail=args.trail)
    scene = open_scene(args.data, args.results, sequence=args.sequence, frames=args.frames,
                       detections=args.detections, flow=args.flow, options=options)
    stats = record_scene(scene, save=args.save, spawn=args.spawn or args.save is None,
                         progress=not args.quiet)
    where = f"{args.save} ({stats.bytes / 1e6:.1f} MB)" if args.save else "the viewer"
    print(f"flowmot view: sequence {scene.reader.sequence}, {stats.frames} frames, "
          f"{len(scene.results)} results folders -> {where} in {stats.seconds:.1f} s")
    if args.save:
        print(f"open it with: rerun {args.save}")
    if args.png is not None and stats.last is not None:
        from flowmot.view.picture import draw_bev

        picture = draw_bev(stats.last, args.png, colour=args.colour)
        print(f"picture of frame {stats.last.index}: {picture}")
    return 0
