"""Evaluate a RESULTS folder against a KITTI-layout root: the whole job, as a function.

``flowmot evaluate`` is a thin wrapper around :func:`evaluate_kitti`; notebooks
and studies can call it directly::

    from flowmot.evaluate import evaluate_kitti
    run = evaluate_kitti("data/sim", "out/ab3dmot", split="val", categories=["Car"])
    print(run.results[0].to_dict()["sAMOTA"])
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flowmot.errors import InputError
from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.metrics import CategoryResult, evaluate_sequences
from flowmot.evaluate.protocol import SCRIPT, Protocol


@dataclass
class KittiEvaluation:
    """Per-category results, plus notes worth showing the user (dropped rows, kept frames)."""

    results: list[CategoryResult]
    notes: list[str] = field(default_factory=list)


def kept_frames_from_run(
    results: str | Path, frames_every: int | None = None
) -> tuple[dict[str, list[int]] | int | None, str]:
    """Which frames to score: per-sequence ids, a step ``K`` (id % K == 0), or None (all).

    ``frames_every`` wins; otherwise ``RESULTS/run.json`` (written by
    ``flowmot track``) is read: ``kept_frames`` (or ``frame_ids``) mapping
    sequences to frame ids, else ``keep_every`` or ``hz`` (at 10 Hz), at top
    level or under ``config``.

    Returns:
        ``(kept, note)``; ``note`` says where the choice came from ("" if all).
    """
    if frames_every is not None:
        if frames_every < 1:
            raise InputError(f"--frames-every must be >= 1, got {frames_every}")
        return int(frames_every), f"scoring frames with id % {frames_every} == 0 (flag)"
    path = Path(results) / "run.json"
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
                raise InputError(f"run.json: {key} must map sequences to frame ids",
                                 path) from None
            return frames, f"scoring the kept frames listed in {path}"
    config = run.get("config") if isinstance(run.get("config"), dict) else {}
    every = run.get("keep_every", config.get("keep_every"))
    hz = run.get("hz", config.get("hz"))
    if every is None and hz is not None:
        ratio = 10.0 / float(hz)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise InputError(f"run.json: hz {hz} is not 10 Hz divided by an integer", path)
        every = round(ratio)
    if every is not None and int(every) > 1:
        return int(every), f"scoring frames with id % {int(every)} == 0 ({path})"
    return None, ""


def evaluate_kitti(
    root: str | Path,
    results: str | Path,
    split: str = "val",
    categories: Sequence[str] = ("Car",),
    iou_threshold: float | None = None,
    metric: str = "3d",
    frames_every: int | None = None,
    allow_missing_scores: bool = False,
    rules: ka.IgnoreRules | None = None,
    with_hota: bool = True,
    progress: bool = True,
    protocol: Protocol = SCRIPT,
) -> KittiEvaluation:
    """Read, check and evaluate every sequence of ``split`` for each category.

    Args:
        root: KITTI-layout root.
        results: RESULTS folder (``data/SSSS.txt``, optional ``run.json``).
        split: ``train``, ``val``, ``all`` or a split file name (``root/splits``).
        categories: names from :data:`~flowmot.evaluate.kitti_adapter.CATEGORIES`
            (or ``"all"``).
        iou_threshold: match gate; default 0.25 for 3D, 0.5 for 2D.
        metric: ``"3d"`` or ``"2d"``.
        frames_every: score only frames with id % K == 0 (overrides ``run.json``).
        allow_missing_scores: accept 17-column results (every score 1).
        rules: KITTI's ignore parameters (default: the devkit's).
        with_hota: also compute HOTA.
        progress: show a progress bar while reading.
        protocol: AB3DMOT's script exactly (default) or the corrected variant
            (:class:`~flowmot.evaluate.protocol.Protocol`).

    Raises:
        InputError: unusable input (see docs/evaluation.md).
    """
    from flowmot.kitti import split_sequences

    root, results = Path(root), Path(results)
    rules = rules or ka.IgnoreRules()
    if not root.is_dir():
        raise InputError("data root not found", root)
    if not results.is_dir():
        raise InputError("results folder not found", results)
    names = _category_names(categories, rules)
    iou = iou_threshold if iou_threshold is not None else (0.25 if metric == "3d" else 0.5)
    if not 0.0 < iou <= 1.0:
        raise InputError(f"the IoU threshold must be in (0, 1], got {iou}")
    sequences = split_sequences(root, split)
    ka.check_result_files(root, results, sequences)
    kept, kept_note = kept_frames_from_run(results, frames_every)
    loaded = _load_sequences(root, results, sequences, kept, metric, allow_missing_scores,
                             protocol, progress)
    notes = ([kept_note] if kept_note else []) + [n for item in loaded for n in item.notes]
    out = []
    for name in names:
        data = [item.category(name, rules) for item in loaded]
        has_output = any(item.has_tracks(name, rules) for item in loaded)
        out.append(evaluate_sequences(data, name, iou, metric, with_hota=with_hota,
                                      has_output=has_output, protocol=protocol))
    return KittiEvaluation(out, notes)


def _category_names(categories: Sequence[str], rules: ka.IgnoreRules) -> list[str]:
    """The evaluated categories in :data:`~flowmot.evaluate.kitti_adapter.CATEGORIES`
    order (``"all"``: every one); an unknown name is an InputError."""
    wanted = [c.lower() for c in categories]
    if "all" in wanted:
        return list(ka.CATEGORIES)
    for c in categories:
        ka.class_rule(c, rules)  # rejects unknown names
    return [name for name in ka.CATEGORIES if name.lower() in wanted]


def _load_sequences(root: Path, results: Path, sequences: Sequence[str], kept, metric: str,
                    allow_missing_scores: bool, protocol: Protocol,
                    progress: bool) -> list[ka.LoadedSequence]:
    """Every sequence through :func:`~flowmot.evaluate.kitti_adapter.load_sequence`, with
    its kept frames (``kept``: a frame step, per-sequence frame lists, or None)."""
    from tqdm import tqdm

    loaded = []
    bar = tqdm(sequences, desc="reading", unit="seq", disable=not progress or len(sequences) < 3)
    for seq in bar:
        frame_ids, every = None, 1
        if isinstance(kept, int):
            every = kept
        elif kept is not None:
            if seq not in kept:
                raise InputError(f"run.json lists no kept frames for sequence {seq}",
                                 results / "run.json")
            frame_ids = np.asarray(kept[seq], dtype=np.int64)
        loaded.append(ka.load_sequence(root, seq, results, frame_ids, metric,
                                       allow_missing_scores, keep_every=every,
                                       protocol=protocol))
    return loaded
