"""The ``flowmot`` command: one console script with sub-commands.

Each sub-command lives in its own module ``flowmot.cli.<name>`` exposing
``add_arguments(parser)`` and ``run(args) -> int``. Modules import heavy
libraries (torch, highway-env) inside ``run`` so that ``flowmot --help`` stays
fast. Bad input raises :class:`flowmot.errors.FlowMOTError`; ``main`` turns it
into one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from flowmot.errors import FlowMOTError, FlowMOTWarning

# sub-command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("flowmot.cli.simulate", "simulate LiDAR traffic into a KITTI-layout root"),
    "train-flow": ("flowmot.cli.train_flow", "train or fine-tune FlowNet3D on scene-flow pairs"),
    "eval-flow": ("flowmot.cli.eval_flow", "evaluate a scene-flow estimator (EPE3D, Acc3DS, ...)"),
    "track": ("flowmot.cli.track", "run FlowMOT or AB3DMOT over a KITTI-layout root"),
    "evaluate": ("flowmot.cli.evaluate", "3D MOT evaluation (sAMOTA, AMOTA, MOTA, ...)"),
    "sweep": ("flowmot.cli.sweep", "frame-rate / speed robustness sweep"),
    "scan-stats": ("flowmot.cli.scan_stats", "statistics of LiDAR scans, simulated or real"),
    "label-stats": ("flowmot.cli.label_stats", "statistics of a root's labels, simulated or real"),
    "demo": ("flowmot.cli.demo", "simulate, track with both trackers, evaluate, draw pictures"),
    "detect": ("flowmot.cli.detect", "replay a simulated detector on a root's labels"),
    "detector-stats": ("flowmot.cli.detector_stats",
                       "how detections err vs labels: recall, miss runs, error autocorrelation"),
    "fit-detector": ("flowmot.cli.fit_detector",
                     "fit the stateful detector model to a root's own detections"),
    "view": ("flowmot.cli.view", "record scans, flow, truth, detections and tracks for Rerun"),
    "detector-check": ("flowmot.cli.detector_check",
                       "replay a detector, track with AB3DMOT and FlowMOT, compare to PointRCNN"),
}


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``flowmot CMD: error: argument --hz: ...``), exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flowmot",
        description="FlowMOT testbed: LiDAR simulation, scene flow, 3D MOT and its evaluation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sub_parser)
        sub_parser.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # a usage error (exit 2, one line) or --help (0)
        return int(stop.code or 0)
    if args.command is None:
        parser.print_help()
        return 2
    _show_warnings_as_lines(f"flowmot {args.command}")
    try:
        return int(args._run(args) or 0)
    except FlowMOTError as error:
        print(f"flowmot {args.command}: error: {error}", file=sys.stderr)
        return 2
    except FileNotFoundError as error:
        print(f"flowmot {args.command}: error: {error.filename}: file not found", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flowmot {args.command}: interrupted", file=sys.stderr)
        return 130


_DEFAULT_SHOWWARNING = warnings.showwarning


def _show_warnings_as_lines(prefix: str) -> None:
    """Print each FlowMOTWarning as one ``PREFIX: warning: message`` line on stderr."""
    default = _DEFAULT_SHOWWARNING

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, FlowMOTWarning):
            print(f"{prefix}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


if __name__ == "__main__":
    sys.exit(main())
