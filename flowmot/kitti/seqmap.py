"""KITTI evaluation seqmap files: one ``SSSS empty 000000 NNNNNN`` row a sequence.

Column 3 is the first frame and column 4 the frame count (TrackEval reads
column 4 as the count; AB3DMOT's script allocates ``col4 - col3 + 1`` frames,
one spare, so the same file works for both).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import NamedTuple

from flowmot.errors import InputError, KittiFormatError
from flowmot.io import atomic_write_text
from flowmot.kitti._text import PathLike, check_columns, data_lines, read_lines, to_int


class SeqmapEntry(NamedTuple):
    """One seqmap row: sequence id, first frame, number of frames."""

    sequence: str
    start: int
    n_frames: int


def read_seqmap(path: PathLike) -> list[SeqmapEntry]:
    """Read a seqmap file.

    Raises:
        KittiFormatError: missing file, not 4 columns, a non-integer frame field.
    """
    entries = []
    for number, text in data_lines(read_lines(path, "seqmap")):
        tokens = text.split()
        check_columns(tokens, (4,), path, number)
        start = to_int(tokens[2], "first frame", path, number)
        count = to_int(tokens[3], "frame count", path, number)
        if start < 0 or count < 0:
            raise KittiFormatError("frame fields must be >= 0", path, number)
        entries.append(SeqmapEntry(tokens[0], start, count))
    return entries


def write_seqmap(
    path: PathLike,
    entries: Mapping[str, int] | Iterable[SeqmapEntry | tuple[str, int] | tuple[str, int, int]],
) -> None:
    """Write a seqmap: ``{sequence: n_frames}`` or ``(sequence, [start,] n_frames)`` rows."""
    items = entries.items() if isinstance(entries, Mapping) else entries
    lines = []
    for item in items:
        if len(item) == 2:
            sequence, start, count = item[0], 0, item[1]
        elif len(item) == 3:
            sequence, start, count = item
        else:
            raise InputError(f"seqmap entry must be (sequence, [start,] n_frames): {item!r}")
        if not str(sequence) or any(c.isspace() for c in str(sequence)):
            raise InputError(f"seqmap sequence id must be non-empty without spaces: {sequence!r}")
        lines.append(f"{sequence} empty {int(start):06d} {int(count):06d}\n")
    atomic_write_text(path, "".join(lines))
