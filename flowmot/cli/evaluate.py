"""`flowmot evaluate`: AB3DMOT-compatible 3D MOT metrics of tracking results on a KITTI root.

Prints a table like the paper's (percentages), writes a summary text and a
PNG of MOTA and sMOTA against recall (``--out``, default ``RESULTS/eval``)
and, with ``--json``, the numbers as fractions (DESIGN.md). When the results
were produced on down-sampled frames (``flowmot track --hz``), only the kept
frames are scored: the kept frames come from ``RESULTS/run.json`` or
``--frames-every K``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

CATEGORY_CHOICES = ("Car", "Pedestrian", "Cyclist", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, metavar="ROOT", help="KITTI-layout root")
    parser.add_argument("--results", required=True, metavar="RESULTS",
                        help="results folder (holds data/SSSS.txt)")
    parser.add_argument("--split", default="val", help="train, val, all, or a split file name")
    parser.add_argument("--category", nargs="+", default=["Car"], metavar="CAT",
                        help="Car, Pedestrian, Cyclist, or all (default Car)")
    parser.add_argument("--iou", type=float, default=None,
                        help="IoU threshold (default 0.25 for 3D, 0.5 for 2D)")
    parser.add_argument("--metric", choices=("3d", "2d"), default="3d",
                        help="similarity: 3D box IoU (default) or 2D image-box IoU")
    parser.add_argument("--iou-2d", dest="metric", action="store_const", const="2d",
                        help="shorthand for --metric 2d")
    parser.add_argument("--json", metavar="OUT", help="write the numbers to this JSON file")
    parser.add_argument("--out", metavar="DIR",
                        help="folder for summary text and PNG (default RESULTS/eval)")
    parser.add_argument("--frames-every", type=int, metavar="K", default=None,
                        help="score only frames with id %% K == 0 (overrides run.json)")
    parser.add_argument("--allow-missing-scores", action="store_true",
                        help="accept 17-column results (no score): every score taken as 1")
    parser.add_argument("--person-neighbour", action="store_true",
                        help="treat KITTI 'Person' as Pedestrian's neighbour class "
                             "(the original drops those rows)")
    parser.add_argument("--no-hota", action="store_true", help="skip HOTA")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")


def kept_frames_from_run(results: Path, frames_every: int | None) -> tuple[dict | None, str]:
    """Kept frame ids per sequence (None: every frame) and a note saying where from.

    ``run.json`` (written by ``flowmot track``) may list them per sequence
    (``kept_frames`` or ``frame_ids``: ``{"0001": [0, 2, ...]}``) or give
    ``keep_every`` (or ``hz`` at 10 Hz), at top level or under ``config``.
    """
    from flowmot.errors import InputError

    if frames_every is not None:
        if frames_every < 1:
            raise InputError(f"--frames-every must be >= 1, got {frames_every}")
        return {"*": frames_every}, f"scoring frames with id % {frames_every} == 0 (flag)"
    path = results / "run.json"
    if not path.is_file():
        return None, ""
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"cannot read run.json: {error}", path) from None
    if not isinstance(run, dict):
        raise InputError("run.json is not a JSON object", path)
    for key in ("kept_frames", "frame_ids"):
        value = run.get(key)
        if isinstance(value, dict):
            try:
                frames = {str(s).zfill(4) if str(s).isdigit() else str(s): [int(f) for f in ids]
                          for s, ids in value.items()}
            except (TypeError, ValueError):
                raise InputError(f"run.json: {key} must map sequences to frame ids", path) from None
            return frames, f"scoring the kept frames listed in {path}"
    config = run.get("config") if isinstance(run.get("config"), dict) else {}
    every = run.get("keep_every", config.get("keep_every"))
    hz = run.get("hz", config.get("hz"))
    if every is None and hz is not None:
        ratio = 10.0 / float(hz)
        every = round(ratio) if abs(ratio - round(ratio)) < 1e-9 else None
        if every is None:
            raise InputError(f"run.json: hz {hz} is not 10 Hz divided by an integer", path)
    if every is not None and int(every) > 1:
        return {"*": int(every)}, f"scoring frames with id % {int(every)} == 0 ({path})"
    return None, ""


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from flowmot.errors import InputError
    from flowmot.evaluate import kitti_adapter as ka
    from flowmot.evaluate import report
    from flowmot.evaluate.metrics import STATUS_OK, evaluate_sequences
    from flowmot.kitti import split_sequences

    root, results = Path(args.data), Path(args.results)
    if not root.is_dir():
        raise InputError("data root not found", root)
    if not results.is_dir():
        raise InputError("results folder not found", results)
    rules = ka.IgnoreRules(person_is_neighbour=args.person_neighbour)
    wanted = [c.lower() for c in args.category]
    if "all" in wanted:
        categories = list(ka.CATEGORIES)
    else:
        for c in args.category:
            ka.class_rule(c, rules)  # rejects unknown names
        categories = [name for name in ka.CATEGORIES if name.lower() in wanted]
    iou = args.iou if args.iou is not None else (0.25 if args.metric == "3d" else 0.5)
    if not 0.0 < iou <= 1.0:
        raise InputError(f"--iou must be in (0, 1], got {iou}")
    sequences = split_sequences(root, args.split)
    ka.check_result_files(root, results, sequences)
    kept, kept_note = kept_frames_from_run(results, args.frames_every)

    loaded, notes = [], [kept_note] if kept_note else []
    for seq in tqdm(sequences, desc="reading", unit="seq", disable=len(sequences) < 3):
        frame_ids, every = None, 1
        if kept is not None and "*" in kept:
            every = kept["*"]
        elif kept is not None:
            if seq not in kept:
                raise InputError(f"run.json lists no kept frames for sequence {seq}",
                                 results / "run.json")
            frame_ids = np.asarray(kept[seq], dtype=np.int64)
        item = ka.load_sequence(root, seq, results, frame_ids, args.metric,
                                args.allow_missing_scores, keep_every=every)
        loaded.append(item)
        notes += item.notes

    evaluated = []
    for category in categories:
        data = [item.category(category, rules) for item in loaded]
        has_output = any(item.has_tracks(category, rules) for item in loaded)
        evaluated.append(evaluate_sequences(data, category, iou, args.metric,
                                            with_hota=not args.no_hota, has_output=has_output))
    table = report.format_table(evaluated)
    print(table, end="")
    for res in evaluated:
        if res.status != STATUS_OK:
            print(f"{res.category}: {res.status} in the evaluated frames", file=sys.stderr)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)

    out = Path(args.out) if args.out else results / "eval"
    tag = f"{args.metric}_iou{iou:g}"
    report.write_text(out / f"summary_{tag}.txt", report.format_summary(evaluated, notes))
    if not args.no_plot:
        report.plot_curves(out / f"curves_{tag}.png", evaluated)
    if args.json:
        report.write_json(args.json, evaluated)
    if not any(r.status == STATUS_OK for r in evaluated):
        reasons = "; ".join(f"{r.category}: {r.status}" for r in evaluated)
        raise InputError(f"the results could not be evaluated ({reasons})", results)
    return 0

