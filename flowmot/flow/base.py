"""The scene-flow estimator base class: the seam ``estimate(pc1, pc2) -> (N1, 3)``.

Its own module so that estimators in other files (``flowmot.flow.icp``) subclass it
without importing the registry module that registers them (no import cycle).

Shared input handling: rows of pc1 or pc2 with NaN/inf coordinates are dropped with a
``RuntimeWarning``; the flow of every remaining pc1 point is returned in the original
order and dropped pc1 rows get zero flow. An empty pc1 gives a (0, 3) result. Clouds of
fewer than :data:`MIN_POINTS` finite points carry no measurable motion (a nearest
neighbour would send a whole scan to one stray return): zero flow, with a
``FlowMOTWarning`` naming the sizes and ``last_status = "too-few-points"``.
"""

from __future__ import annotations

import warnings

import numpy as np

from flowmot.errors import FlowMOTWarning, InputError

#: Fewer finite points than this in either cloud: zero flow, status ``"too-few-points"``.
MIN_POINTS = 10


def as_xyz(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] < 3:
        if a.size == 0:
            return np.zeros((0, 3), np.float32)
        raise InputError(f"{name} must be an (N, 3) array, got shape {a.shape}")
    return a[:, :3]


def same_cloud(pc1: np.ndarray, pc2: np.ndarray) -> bool:
    """Whether the two clouds are the same array of points (a repeated scan): no motion
    can be observed, so estimators answer zero flow and flag it (``"identical"``)."""
    return pc1.shape == pc2.shape and bool(np.array_equal(pc1, pc2))


def query_mask(query, n: int) -> np.ndarray:
    """The ``(n,)`` boolean mask of a query: a boolean mask or an array of row indices."""
    q = np.asarray(query)
    if q.dtype == bool:
        if q.shape != (n,):
            raise InputError(f"query mask of shape {q.shape} for a cloud of {n} points")
        return q
    mask = np.zeros(n, bool)
    idx = q.astype(np.int64).reshape(-1)
    if len(idx) and (idx.min() < 0 or idx.max() >= n):
        raise InputError(f"query indices outside 0..{n - 1}")
    mask[idx] = True
    return mask


class Estimator:
    """Base class: input cleaning; subclasses implement ``_estimate`` on clean clouds.

    **Queries.** A caller that reads the flow of only some pc1 points (FlowMOT reads the
    points in its tracklets' boxes) passes them as ``query``; the other rows come back NaN
    (never read, and never mistaken for a measured zero). Estimators still see both whole
    clouds as context. ``_estimate_at`` answers a query (an empty one too: a stateful
    estimator, such as the odometry of ``icp``, still sees every pair of its sequence);
    its default computes the full flow and keeps the query's rows, so every estimator
    answers queries, and those that can save work (``icp``, FlowNet3D, ``nn``) override it
    with results equal to the full path's on the queried rows.
    """

    cache_key: str = "estimator"
    #: What the last call did: ``"ok"``, or why its flow is not the estimator's own
    #: (``"too-few-points"``; subclasses add theirs).
    last_status: str = "ok"

    def estimate(self, pc1, pc2, query=None) -> np.ndarray:
        """Flow (N1, 3) float32 of every pc1 point into pc2's frame (of the ``query`` rows
        only, the rest NaN, when a query mask or index array is given)."""
        pc1, pc2 = as_xyz(pc1, "pc1"), as_xyz(pc2, "pc2")
        want = None if query is None else query_mask(query, len(pc1))
        ok1, ok2 = np.isfinite(pc1).all(1), np.isfinite(pc2).all(1)
        if not (ok1.all() and ok2.all()):
            warnings.warn(f"{self.cache_key}: dropping {int((~ok1).sum())} pc1 and "
                          f"{int((~ok2).sum())} pc2 points with NaN/inf coordinates "
                          "(their flow is zero)", RuntimeWarning, stacklevel=2)
        out = np.zeros((len(pc1), 3), np.float32)
        if want is not None:
            out[~want] = np.nan
        c1, c2 = pc1[ok1], pc2[ok2]
        if len(c1) == 0:
            return out
        if len(c1) < MIN_POINTS or len(c2) < MIN_POINTS:
            self.last_status = "too-few-points"
            warnings.warn(f"{self.cache_key}: clouds of {len(c1)} and {len(c2)} points "
                          f"(fewer than {MIN_POINTS} in one): no motion can be measured; zero "
                          "flow", FlowMOTWarning, stacklevel=2)
            return out
        self.last_status = "ok"
        if want is None:
            out[ok1] = self._estimate(c1, c2)
        else:
            rows = want[ok1]
            out[np.flatnonzero(ok1)[rows]] = self._estimate_at(c1, c2, np.flatnonzero(rows))
        return out

    def _estimate(self, pc1: np.ndarray, pc2: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _estimate_at(self, pc1: np.ndarray, pc2: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Flow ``(len(rows), 3)`` of the pc1 points ``rows`` (clean clouds)."""
        return self._estimate(pc1, pc2)[rows]
