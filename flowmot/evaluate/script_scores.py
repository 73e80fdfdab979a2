"""Track scores pass by pass, with the float arithmetic of AB3DMOT's evaluation script.

The script keeps the tracker rows in memory across the passes of its recall
sweep. At the start of every pass it replaces each row's score by its track's
mean within the sequence, computed as Python's ``sum(list) / float(len(list))``
over the rows in frame order: on the first pass over the scores read from the
file, on every later pass over the *previous pass's means* (n copies of one
float). A plain left-to-right float sum of n copies of x, divided by n, is not
always x, so a track's score can drift by a float step from one pass to the
next, and a threshold that was one track's mean in the first pass can end up a
step above that track's score in the pass that uses it.

This module reproduces those numbers exactly, vectorised: a left-to-right sum
per track (one numpy addition per row rank, never numpy's pairwise summation),
then the division. ``sum()`` is a plain left-to-right sum up to CPython 3.11,
which is what the script's published numbers were made with (CPython 3.12
made ``sum()`` of floats compensated); the sums here never depend on the
interpreter running them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def sequential_sum(values: Iterable[float]) -> float:
    """``v0 + v1 + ...`` left to right in float64 (the script's running totals)."""
    total = 0.0
    for value in values:
        total += float(value)
    return total


def track_sums(track: np.ndarray, values: np.ndarray, n_track: int) -> np.ndarray:
    """Per-track left-to-right sums of ``values`` taken in row order.

    Args:
        track: ``(R,)`` track index of each row.
        values: ``(R,)`` float64 values.
        n_track: number of tracks.
    """
    track = np.asarray(track, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    acc = np.zeros(n_track)
    if len(track) == 0:
        return acc
    order = np.argsort(track, kind="stable")
    counts = np.bincount(track, minlength=n_track)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(track)) - starts[track[order]]
    by_rank = np.argsort(rank, kind="stable")
    rows = order[by_rank]
    bounds = np.searchsorted(rank[by_rank], np.arange(int(counts.max()) + 1))
    for r in range(len(bounds) - 1):
        sl = rows[bounds[r]:bounds[r + 1]]  # at most one row per track at each rank
        acc[track[sl]] += values[sl]
    return acc


def repeated_sums(x: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``x[t] + x[t] + ...`` (``counts[t]`` terms) left to right, for every ``t``."""
    x = np.asarray(x, dtype=np.float64)
    counts = np.asarray(counts, dtype=np.int64)
    order = np.argsort(-counts, kind="stable")
    xs, ns = x[order], counts[order]
    acc = np.zeros(len(xs))
    if len(xs):
        # the tracks with more than i rows are a prefix of the descending order
        alive = len(ns) - np.cumsum(np.bincount(ns, minlength=int(ns[0]) + 1))
        for i in range(int(ns[0])):
            acc[:alive[i]] += xs[:alive[i]]
    out = np.empty(len(xs))
    out[order] = acc
    return out


class ScriptScores:
    """The per-track scores each pass of the script compares with its threshold.

    ``first()`` gives pass 0's means of the file's scores; each ``next()`` the
    following pass's re-averaged means. A track whose mean stops changing keeps
    it (the map from one pass to the next depends on the mean and the row count
    only), so later passes recompute only the tracks still moving.

    Args:
        track: ``(R,)`` track index of each tracker row, rows in frame order.
        row_scores: ``(R,)`` scores as read from the results files.
        n_track: number of tracks.
    """

    def __init__(self, track: np.ndarray, row_scores: np.ndarray, n_track: int):
        self.counts = np.maximum(np.bincount(np.asarray(track, np.int64), minlength=n_track), 1)
        self.current = track_sums(track, row_scores, n_track) / self.counts.astype(np.float64)
        self._moving = np.ones(n_track, bool)
        self.passes = 1

    def first(self) -> np.ndarray:
        """Pass 0's track means (call before any ``next``)."""
        if self.passes != 1:
            raise RuntimeError("first() is pass 0's scores; next() was already called")
        return self.current.copy()

    def next(self) -> np.ndarray:
        """The next pass's means: each track's previous mean, re-averaged."""
        idx = np.flatnonzero(self._moving)
        counts = self.counts[idx]
        new = repeated_sums(self.current[idx], counts) / counts.astype(np.float64)
        self._moving[idx[new == self.current[idx]]] = False
        self.current[idx] = new
        self.passes += 1
        return self.current.copy()
