"""Argparse types for numeric flags: finite, in range, checked at parse time.

Below the CLI so that the typed job configs (``flowmot.config``) of the library can name
their flags' types; ``flowmot.cli.args`` re-exports them. Every numeric flag of every
sub-command uses one of these, so ``--hz nan``,
``--batch-size 0`` or ``--max-pairs -1`` stop before any work with argparse's
one-line usage error (exit status 2) naming the flag and its valid range::

    flowmot track: error: argument --hz: must be a finite number > 0, got 'nan'

The types are small callables (not closures) so that ``repr`` and pickling
work, and the range text is built once from the bounds.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


@dataclass(frozen=True)
class _Number:
    """A number parsed by ``convert`` within optional bounds (``*_open``: strict)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    noun: ClassVar[str] = "a number"
    convert: ClassVar[Callable[[str], float]] = float

    @property
    def valid(self) -> str:
        """The valid range in words, e.g. ``a finite number > 0``."""
        bounds = _range_text(self.lo, self.hi, self.lo_open, self.hi_open)
        return self.noun + (f" {bounds}" if bounds else "")

    def __call__(self, text: str):
        try:
            value = type(self).convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}") from None
        bad = not math.isfinite(value)
        if self.lo is not None:
            bad |= value <= self.lo if self.lo_open else value < self.lo
        if self.hi is not None:
            bad |= value >= self.hi if self.hi_open else value > self.hi
        if bad:
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}")
        return value


class FiniteFloat(_Number):
    """A finite float within optional bounds."""

    noun = "a finite number"
    convert = float


class BoundedInt(_Number):
    """An integer within optional inclusive bounds."""

    noun = "an integer"
    convert = int


def finite_float(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 hi_open: bool = False) -> FiniteFloat:
    """Argparse type: a finite float in ``[lo, hi]`` (``lo_open``/``hi_open`` exclude a bound)."""
    return FiniteFloat(lo, hi, lo_open, hi_open)


def int_range(lo: int | None = None, hi: int | None = None) -> BoundedInt:
    """Argparse type: an integer in ``[lo, hi]`` (either bound may be None)."""
    return BoundedInt(lo, hi)


positive_float = finite_float(0.0, lo_open=True)
non_negative_float = finite_float(0.0)
fraction = finite_float(0.0, 1.0)
positive_int = int_range(1)
non_negative_int = int_range(0)
seed_int = int_range(0, 2**32 - 1)
sequence_count = int_range(1, 10000)  # 4-digit KITTI sequence ids
frame_count = int_range(2)  # a sequence needs two frames for one flow pair
worker_count = int_range(1, 256)
thread_count = int_range(0, 1024)  # 0: torch's default
