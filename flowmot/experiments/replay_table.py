"""The KITTI replay table (docs/replay.md): a replayed root re-detected, tracked, evaluated.

Run::

    python -m flowmot.experiments.replay_table ROOT [--work DIR] [--flows F ...] [--hz 10 5]
                                               [--keep-detections]

On a root made by ``flowmot simulate --replay`` it runs the replay's simulated detector
again on the root's scans (:func:`flowmot.datasets.replay.redetect_replay`: the preset as
the code defines it now), then tracks Car with AB3DMOT and with FlowMOT and each flow
estimator of :data:`FLOWS` at 10 and 5 Hz over every sequence, evaluates each run at 3D
IoU 0.25 and 0.7 (:func:`flowmot.experiments.steps.track_and_evaluate`, as ``flowmot
track`` and ``flowmot evaluate``) and prints the markdown table with the paper's KITTI
val numbers beside it. Scene flow comes from the root's flow cache (``ROOT/cache/
scene_flow``): it depends on the scans only, so after a re-detection no pair is computed
again.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from flowmot.errors import InputError
from flowmot.experiments.results import PAPER
from flowmot.experiments.steps import track_and_evaluate

#: FlowMOT's flow estimators in the table, each a row of its own.
FLOWS = ("icp", "flownet3d")
FLOW_NAMES = {"icp": "`icp`", "flownet3d": "FlowNet3D"}
RATES = (10, 5)  # [Hz] the paper's frame rates (5 Hz: the even frames)
IOUS = (0.25, 0.7)  # the paper's 3D IoU thresholds for Car
#: the table's columns: (frame rate [Hz], 3D IoU threshold)
CELLS = tuple((hz, iou) for hz in RATES for iou in IOUS)


def runs(flows: tuple[str, ...] = FLOWS) -> dict[str, tuple[str, str]]:
    """Row name -> (tracker, flow estimator) of every tracked row, AB3DMOT first."""
    rows = {"AB3DMOT": ("ab3dmot", "zero")}
    rows.update({f"FlowMOT ({FLOW_NAMES.get(f, f)})": ("flowmot", f) for f in flows})
    return rows


def replay_table(root: Path, work: Path, flows: tuple[str, ...] = FLOWS,
                 redetect: bool = True, rates: tuple[int, ...] = RATES
                 ) -> dict[str, dict[tuple[int, float], dict]]:
    """Every cell of the table: ``{row name: {(hz, iou): evaluate's Car metrics}}``, the
    columns of ``rates`` only.

    ``redetect``: run the detector again first (and drop the results in ``work``, which
    were tracked on the old detections); without it, finished runs in ``work`` are reused.
    """
    from flowmot.datasets.replay import redetect_replay

    if redetect:
        redetect_replay(root, show_progress=False)
        shutil.rmtree(work, ignore_errors=True)  # our own results folder: stale detections
    table: dict[str, dict[tuple[int, float], dict]] = {}
    for name, (tracker, flow) in runs(flows).items():
        for hz, iou in ((hz, iou) for hz in rates for iou in IOUS):
            results = work / f"res-{tracker}-{flow}-{hz}hz"
            table.setdefault(name, {})[(hz, iou)] = track_and_evaluate(
                root, results, tracker, flow, hz, split="all", category="Car", iou=iou,
                cache=root / "cache" / "scene_flow")
    return table


def format_table(table: dict[str, dict[tuple[int, float], dict]], source: str) -> str:
    """The markdown table: our rows (sAMOTA %), FlowMOT − AB3DMOT per flow, the paper's."""
    cells = [c for c in CELLS if c in table["AB3DMOT"]]
    header = ["| method | source | " + " | ".join(f"Car {hz} Hz IoU {iou:g}"
                                                  for hz, iou in cells) + " |",
              "| --- | --- |" + " ---: |" * len(cells)]

    def row(name: str, where: str, values: list[float], signed: bool = False) -> str:
        text = [f"{v:+.2f}" if signed else f"{v:.2f}" for v in values]
        return f"| {name} | {where} | " + " | ".join(t.replace("-", "−") for t in text) + " |"

    ours = {name: [100 * row_cells[c]["sAMOTA"] for c in cells]
            for name, row_cells in table.items()}
    lines = header + [row(name, source, values) for name, values in ours.items()]
    base = ours["AB3DMOT"]
    lines += [row(f"{name} − AB3DMOT", "replay", [a - b for a, b in zip(values, base,
                                                                          strict=True)], True)
              for name, values in ours.items() if name != "AB3DMOT"]
    lines += [row(method, "paper (KITTI val, PointRCNN)",
                  [PAPER[("Car", hz, iou)][method][0] for hz, iou in cells])
              for method in ("AB3DMOT", "FlowMOT")]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="a root made by flowmot simulate --replay")
    parser.add_argument("--work", type=Path, default=None,
                        help="folder of the tracking results (default ROOT/replay_table)")
    parser.add_argument("--flows", nargs="+", default=list(FLOWS),
                        help=f"FlowMOT's flow estimators, a row each ({' '.join(FLOWS)})")
    parser.add_argument("--hz", type=int, nargs="+", default=list(RATES), choices=RATES,
                        help="the frame rates (columns) to build (10 5)")
    parser.add_argument("--keep-detections", action="store_true",
                        help="track the root's detections as they are (finished runs in "
                             "--work are reused)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    work = args.work or args.root / "replay_table"
    try:
        table = replay_table(args.root, work, tuple(args.flows),
                             redetect=not args.keep_detections, rates=tuple(args.hz))
    except InputError as error:
        print(f"replay_table: error: {error}", file=sys.stderr)
        return 2
    print(format_table(table, source_name(args.root)))
    return 0


def source_name(root: Path) -> str:
    """``replay (10 train sequences)``: what a root replays, for the table's source column."""
    from flowmot.datasets.replay import replayed_settings
    from flowmot.kitti import KITTI_VAL_SEQUENCES

    sequences = replayed_settings(root).sequences
    splits = {"val" if s in KITTI_VAL_SEQUENCES else "train" for s in sequences}
    split = f"{splits.pop()} " if len(splits) == 1 else ""
    return f"replay ({len(sequences)} {split}sequence{'s' * (len(sequences) != 1)})"


if __name__ == "__main__":
    sys.exit(main())
