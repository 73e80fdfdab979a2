"""Line-oriented parsing helpers shared by the KITTI readers.

Every error is a :class:`~flowmot.errors.KittiFormatError` that names the
file and the 1-based line, so the CLI can print ``path:line: reason``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence

from flowmot.errors import KittiFormatError

PathLike = str | os.PathLike[str]


def read_lines(path: PathLike, what: str) -> list[str]:
    """All lines of a text file; missing or unreadable files raise KittiFormatError."""
    try:
        with open(path, encoding="utf-8") as handle:
            return handle.read().splitlines()
    except FileNotFoundError:
        raise KittiFormatError(f"{what} file not found", path) from None
    except IsADirectoryError:
        raise KittiFormatError(f"expected a {what} file, found a folder", path) from None
    except UnicodeDecodeError:
        raise KittiFormatError(f"{what} file is not UTF-8 text", path) from None
    except OSError as error:
        raise KittiFormatError(f"cannot read {what} file: {error.strerror}", path) from None


def data_lines(lines: Sequence[str]) -> Iterator[tuple[int, str]]:
    """``(line_number, stripped_text)`` of the non-blank lines."""
    for number, text in enumerate(lines, start=1):
        text = text.strip()
        if text:
            yield number, text


def data_line_numbers(path: PathLike, what: str) -> list[int]:
    """1-based line numbers of the non-blank lines: row ``k`` of a parsed file is on line
    ``data_line_numbers(path)[k]`` (for errors found after parsing)."""
    return [number for number, _ in data_lines(read_lines(path, what))]


def to_float(token: str, column: str, path: PathLike, line: int) -> float:
    """Parse a finite float, or raise naming the column."""
    try:
        value = float(token)
    except ValueError:
        raise KittiFormatError(f"{column} is not a number: {token!r}", path, line) from None
    if not math.isfinite(value):
        raise KittiFormatError(f"{column} is not finite: {token!r}", path, line)
    return value


def to_int(token: str, column: str, path: PathLike, line: int) -> int:
    """Parse an integer (``"3"`` or an integral float such as ``"3.0"``) that fits int64."""
    try:
        value = int(token)
    except ValueError:
        number = to_float(token, column, path, line)
        if number != int(number):
            raise KittiFormatError(f"{column} must be an integer: {token!r}", path, line) from None
        value = int(number)
    if not -(2**63) <= value < 2**63:
        raise KittiFormatError(f"{column} {token} does not fit a 64-bit integer", path, line)
    return value


def check_columns(
    tokens: Sequence[str], expected: Sequence[int], path: PathLike, line: int
) -> None:
    """Raise unless the line has one of the ``expected`` column counts."""
    if len(tokens) not in expected:
        want = " or ".join(str(n) for n in expected)
        raise KittiFormatError(f"expected {want} columns, found {len(tokens)}", path, line)
