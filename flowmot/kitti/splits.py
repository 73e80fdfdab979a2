"""Train/val splits of a KITTI-layout root, and frame down-sampling.

A root may hold ``splits/<split>.txt`` (one sequence id a line; ``flowmot
simulate`` writes ``train.txt`` and ``val.txt``). A root without such a file
is real KITTI and uses the standard split of the 21 training sequences
(AB3DMOT / the FlowMOT paper): val = 0001 0006 0008 0010 0012 0013 0014 0015
0016 0018 0019, train = the other sequences of 0000-0020. ``all`` means every
sequence present under ``training/velodyne`` or ``training/label_02``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import PathLike, data_lines, read_lines
from flowmot.kitti.layout import normalise_sequence, split_path

KITTI_VAL_SEQUENCES: tuple[str, ...] = tuple(
    f"{s:04d}" for s in (1, 6, 8, 10, 12, 13, 14, 15, 16, 18, 19)
)
KITTI_TRAIN_SEQUENCES: tuple[str, ...] = tuple(
    f"{s:04d}" for s in range(21) if f"{s:04d}" not in KITTI_VAL_SEQUENCES
)
_STANDARD = {"train": KITTI_TRAIN_SEQUENCES, "val": KITTI_VAL_SEQUENCES}
_SEQUENCE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


def read_split_file(path: PathLike) -> list[str]:
    """Sequence ids of a split file (blank lines and ``#`` comments ignored)."""
    sequences = []
    for number, text in data_lines(read_lines(path, "split")):
        text = text.split("#", 1)[0].strip()
        if not text:
            continue
        if len(text.split()) != 1:
            raise KittiFormatError(f"expected one sequence id, found {text!r}", path, number)
        if not _SEQUENCE_ID.fullmatch(text):  # e.g. ../../etc: a path, never looked up
            raise KittiFormatError(f"{text!r} is not a sequence id (digits, like 0001, or "
                                   "letters, digits, '_' and '-')", path, number)
        sequences.append(normalise_sequence(text))
    return sequences


def present_sequences(root: PathLike) -> list[str]:
    """Sequences with a ``training/velodyne/SSSS`` folder or a ``label_02/SSSS.txt``."""
    training = Path(root) / "training"
    found = set()
    velodyne, labels = training / "velodyne", training / "label_02"
    if velodyne.is_dir():
        found.update(entry.name for entry in os.scandir(velodyne) if entry.is_dir())
    if labels.is_dir():
        found.update(p.stem for p in labels.glob("*.txt"))
    return sorted(found)


def split_sequences(root: PathLike, split: str) -> list[str]:
    """Sequence ids of ``split`` for the root.

    ``<root>/splits/<split>.txt`` wins when present; otherwise ``train`` and
    ``val`` are KITTI's standard split and ``all`` is every present sequence.

    Raises:
        InputError: an unknown split without a split file, or ``all`` on a
            root without sequences.
    """
    path = split_path(root, split)
    if path.is_file():
        return read_split_file(path)
    if split in _STANDARD:
        return list(_STANDARD[split])
    if split == "all":
        sequences = present_sequences(root)
        if not sequences:
            raise InputError(
                "no sequences found under training/velodyne or training/label_02", Path(root)
            )
        return sequences
    raise InputError(f"unknown split {split!r}: no split file", path)


def downsample_frames(
    frame_ids: Iterable[int] | np.ndarray, keep_every: int = 1, drop: Iterable[int] = ()
) -> np.ndarray:
    """Frame ids kept after down-sampling: ``id % keep_every == 0`` and not in ``drop``.

    ``keep_every=2`` turns 10 Hz into 5 Hz by keeping the even frames, as the
    FlowMOT paper does; ``drop`` removes explicit frames (simulated sensor
    drop-outs). The input order is kept.
    """
    if int(keep_every) != keep_every or keep_every < 1:
        raise InputError(f"keep_every must be a positive integer, got {keep_every}")
    ids = np.asarray(list(frame_ids) if not isinstance(frame_ids, np.ndarray) else frame_ids)
    ids = ids.astype(np.int64).reshape(-1)
    keep = (ids % int(keep_every) == 0) & ~np.isin(ids, np.fromiter(drop, dtype=np.int64))
    return ids[keep]


def keep_every_for_hz(hz: float, base_hz: float = 10.0) -> int:
    """Down-sampling step for a target rate: 10 -> 1, 5 -> 2, 2.5 -> 4 (at 10 Hz).

    Raises:
        InputError: ``base_hz / hz`` is not a positive integer.
    """
    if hz <= 0:
        raise InputError(f"frame rate must be positive, got {hz} Hz")
    ratio = base_hz / hz
    step = round(ratio)
    if step < 1 or not math.isclose(ratio, step, rel_tol=1e-9):
        raise InputError(
            f"{hz} Hz is not {base_hz} Hz divided by an integer (use e.g. 10, 5, 2.5, 2)"
        )
    return int(step)


def write_split_file(path: PathLike, sequences: Iterable[str | int]) -> None:
    """Write a split file (one 4-digit sequence id a line), atomically."""
    atomic_write_text(path, "".join(f"{normalise_sequence(s)}\n" for s in sequences))
