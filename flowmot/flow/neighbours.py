"""Fixed-radius neighbour queries on a scan sorted into xy columns (numba).

The flow's ICP loops (:mod:`flowmot.flow.icp`'s cluster ICP, :mod:`flowmot.flow.odometry`'s
point-to-plane refinement and residual) ask thousands of times a call for the nearest pc2
point *within a small radius* (0.2-1 m), mostly near the point they matched the iteration
before. A k-d tree answers each query from its root; :class:`Columns` answers it from the
xy columns within the radius (laid out once by a counting sort, each sorted by height),
the query's own column first, over the heights within the best distance so far, skipping
columns farther than it; a hint (the last match) starts that distance small. The answers
are :meth:`scipy.spatial.cKDTree.query`'s with the same ``distance_upper_bound``: the same
squared distance (summed x, y, z in that order), the same strict test
``d**2 < radius**2``, the same ``sqrt`` (tested against the tree); between two points
exactly as near (measure zero on scans) the lower index is returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def column_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(per-column minimum, maximum) of a 2-D array: ``a.min(0), a.max(0)``, one column at a
    time (measured: an axis-0 min or max of a tall (N, 3) array takes ~15x longer than the
    three column reductions; the values are the same)."""
    lo = np.array([a[:, k].min() for k in range(a.shape[1])], a.dtype)
    hi = np.array([a[:, k].max() for k in range(a.shape[1])], a.dtype)
    return lo, hi


def load_kernels() -> None:
    """Run each numba kernel of :class:`Columns` once on a few points, so that loading them
    from numba's cache (a fraction of a second) happens when their user is built (the
    odometry, the ``icp`` estimator), not inside the first pair it is timed on."""
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0), [0.0]), -1).reshape(-1, 3)
    columns = Columns(grid, 1.0)
    columns.nearest(grid, 0.5, np.arange(len(grid)))
    columns.any_within(grid, 0.5)


#: most xy columns :class:`Columns` lays out (wider columns past it: still exact)
MAX_COLUMNS = 1_000_000


class Columns:
    """``cloud`` (N, 3+) sorted into xy columns at least ``width`` wide, each by height.

    A query of radius r (:meth:`nearest`, :meth:`any_within`; any r) scans the columns
    within ``ceil(r / width)`` of its own, each over the heights within r (within the best
    distance found so far, for :meth:`nearest`)."""

    def __init__(self, cloud: np.ndarray, width: float):
        cloud = np.ascontiguousarray(cloud[:, :3], np.float64)
        self.cloud = cloud  # in its own order (the hints' indices)
        self.n, self.width = len(cloud), float(width)
        if self.n == 0:
            self.low, self.size, self.shape = np.zeros(2), self.width, np.ones(2, np.int64)
            self.points, self.order = cloud, np.zeros(0, np.int64)
            self.starts = np.zeros(2, np.int64)
            return
        low, high = column_bounds(cloud[:, :2])
        self.low = low
        # a hair wider than asked, so that rounding in the column of a point never puts
        # one within ``width`` of a query two columns away
        self.size = max(self.width * (1 + 1e-9), float(np.sqrt(np.prod(high - low + self.width)
                                                                / MAX_COLUMNS)))
        self.shape = np.floor((high - low) / self.size).astype(np.int64) + 1
        self.order, self.starts, self.points = _sort_columns(
            cloud, np.argsort(cloud[:, 2]), low, self.size, int(self.shape[0]),
            int(self.shape[1]))

    def _reach(self, radius: float) -> int:
        """Columns a query of ``radius`` scans on each side of its own."""
        return max(1, int(np.ceil(radius / self.size + 1e-12)))

    def nearest(self, queries: np.ndarray, radius: float,
                hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of each query's nearest point closer than ``radius`` (inf and
        ``n`` where none), as ``cKDTree.query(queries, k=1, distance_upper_bound=radius)``.

        ``hint``: per query, the index of a point likely near (an ICP's previous match; -1
        or ``n``: none). It changes no answer: its distance only bounds the search, which
        is then a fraction of the radius."""
        queries = np.ascontiguousarray(queries[:, :3], np.float64)
        hint = np.zeros(0, np.int64) if hint is None else np.ascontiguousarray(hint, np.int64)
        if len(hint) and len(hint) != len(queries):
            raise ValueError(f"{len(hint)} hints for {len(queries)} queries")
        return _nearest_in_columns(self.points, self.cloud, self.order, self.starts, queries,
                                   hint, self.low, self.size, int(self.shape[0]),
                                   int(self.shape[1]), float(radius), radius * radius,
                                   self._reach(radius))

    def knn(self, queries: np.ndarray, k: int = 1,
            radius: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of each query's ``k`` nearest points, nearest first, as
        ``cKDTree.query(queries, k, distance_upper_bound=radius)`` (shapes ``(Q,)`` for
        ``k=1``, else ``(Q, k)``; inf and ``n`` past the cloud's size or, with a ``radius``,
        where fewer points are closer than it): the same squared distances and ``sqrt``."""
        queries = np.ascontiguousarray(queries[:, :3], np.float64)
        bound2 = np.inf if radius is None else float(radius) ** 2
        d2, index = _knn_in_columns(self.points, self.order, self.starts, queries, self.low,
                                    self.size, int(self.shape[0]), int(self.shape[1]), int(k),
                                    bound2)
        dist = np.sqrt(d2)
        return (dist[:, 0], index[:, 0]) if k == 1 else (dist, index)

    def any_within(self, queries: np.ndarray, radius: float) -> np.ndarray:
        """Mask of the ``queries`` with a point closer than ``radius``."""
        queries = np.ascontiguousarray(queries[:, :3], np.float64)
        if self.n == 0 or len(queries) == 0:
            return np.zeros(len(queries), bool)
        return _any_in_columns(self.points, self.cloud, self.order, self.starts, queries,
                               self.low, self.size, int(self.shape[0]), int(self.shape[1]),
                               float(radius), radius * radius, self._reach(radius))


@njit(cache=True, nogil=True)
def _sort_columns(cloud, by_height, low, size, nx, ny):  # pragma: no cover
    """(order of the points by column, then height; start of each column in it; the
    points in that order), from their order by height."""
    n = len(cloud)
    keys = np.empty(n, np.int64)
    for i in range(n):
        keys[i] = (int(np.floor((cloud[i, 0] - low[0]) / size)) * ny
                   + int(np.floor((cloud[i, 1] - low[1]) / size)))
    starts = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        starts[keys[i] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(n, np.int64)
    for i in by_height:  # a counting sort by column, stable over the height order
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    points = np.empty((n, 3))
    for k in range(n):
        points[k, 0], points[k, 1], points[k, 2] = cloud[order[k], 0], cloud[order[k], 1], \
            cloud[order[k], 2]
    return order, starts, points


@njit(cache=True, nogil=True)
def _first_at_height(cloud, lo, hi, z):  # pragma: no cover
    """The first row of ``lo:hi`` (a column's points, sorted by height) at height ``z`` or
    above (``hi``: none)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if cloud[mid, 2] < z:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _first_within_height(cloud, lo, hi, z, best):  # pragma: no cover
    """The first row of ``lo:hi`` (a column's points, sorted by height) that can lie within
    ``sqrt(best)`` of height ``z``. A point at |dz| with dz * dz above the best squared
    distance is no nearer: rounding is monotonic, so its squared distance (a sum of
    non-negative terms) is not below; the search starts a hair below z - sqrt(best)."""
    return _first_at_height(cloud, lo, hi, z - np.sqrt(best) - 1e-6 * (1.0 + abs(z)))


@njit(cache=True, nogil=True)
def _gap(v, low, index, size):  # pragma: no cover
    """Distance along one axis from ``v`` to column ``index`` (0 inside it), less a margin
    far above rounding, so that a column is never skipped for rounding alone."""
    return max(max(0.0, low + index * size - v, v - (low + (index + 1) * size)) - 1e-7, 0.0)


@njit(cache=True, nogil=True)
def _scan_column(cloud, order, lo, hi, x, y, z, best, arg, n, first):  # pragma: no cover
    """:func:`_scan` over one column's points ``lo:hi`` (sorted by height): outwards from
    height ``z``, up, then down, each way until a point's height gap alone exceeds the
    best distance so far (its squared distance, a sum of non-negative terms, is then no
    less: rounding is monotonic; so is every point farther that way). The nearest points
    come first, so the best distance shrinks before the far heights are reached; the
    answer is the same as scanning every row (the least squared distance, then the lowest
    index)."""
    mid = _first_at_height(cloud, lo, hi, z)
    for way in range(2):
        start, stop, step = (mid, hi, 1) if way == 0 else (mid - 1, lo - 1, -1)
        for i in range(start, stop, step):
            ez = cloud[i, 2] - z
            if ez * ez > best:
                break
            ex, ey = cloud[i, 0] - x, cloud[i, 1] - y
            d2 = ex * ex + ey * ey + ez * ez
            if d2 < best or (d2 == best and arg < n and order[i] < arg):
                best, arg = d2, order[i]
                if first:
                    return best, arg
    return best, arg


@njit(cache=True, nogil=True)
def _scan(cloud, order, starts, x, y, z, low, size, nx, ny, r2, n, reach, first,
          best, arg):  # pragma: no cover
    """(squared distance, index) of the nearest point closer than ``sqrt(r2)`` to (x, y, z)
    ((r2, n): none) among the columns up to ``reach`` columns away; with ``first``, of the
    first such point found. ``best, arg``: the best so far (``r2, n``: none). The query's
    own column comes first; a column farther in xy than the best so far (with a margin far
    above rounding) is skipped."""
    cx = int(np.floor((x - low[0]) / size))
    cy = int(np.floor((y - low[1]) / size))
    if cx < -reach or cx >= nx + reach or cy < -reach or cy >= ny + reach:
        return best, arg  # off the grid by more than the reach: nothing within r
    if 0 <= cx < nx and 0 <= cy < ny:
        c = cx * ny + cy
        best, arg = _scan_column(cloud, order, starts[c], starts[c + 1], x, y, z, best, arg,
                                 n, first)
        if first and arg < n:
            return best, arg
        # every other column is farther than one of its own column's borders (with the
        # margin of the test below): past all four, none can hold a nearer point
        g = min(x - (low[0] + cx * size), low[0] + (cx + 1) * size - x,
                y - (low[1] + cy * size), low[1] + (cy + 1) * size - y) - 1e-7
        g = max(g, 0.0)
        if g * g > best:
            return best, arg
    for ix in range(max(cx - reach, 0), min(cx + reach, nx - 1) + 1):
        gx = _gap(x, low[0], ix, size)
        for iy in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
            if ix == cx and iy == cy:
                continue
            gy = _gap(y, low[1], iy, size)
            if gx * gx + gy * gy > best:
                continue
            c = ix * ny + iy
            best, arg = _scan_column(cloud, order, starts[c], starts[c + 1], x, y, z, best,
                                     arg, n, first)
            if first and arg < n:
                return best, arg
    return best, arg


@njit(cache=True, nogil=True)
def _any_in_columns(cloud, original, order, starts, queries, low, size, nx, ny, r, r2,
                    reach):  # pragma: no cover
    """Per query, whether a point lies closer than ``sqrt(r2)``. The last point found is
    tried first (consecutive queries of a scan are near each other, so it often is
    near enough: one distance instead of a search); any such point answers the same."""
    out = np.zeros(len(queries), np.bool_)
    n = len(cloud)
    last = n
    for q in range(len(queries)):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        if last < n:
            ex, ey, ez = original[last, 0] - x, original[last, 1] - y, original[last, 2] - z
            if ex * ex + ey * ey + ez * ez < r2:
                out[q] = True
                continue
        _, arg = _scan(cloud, order, starts, x, y, z, low, size, nx, ny, r2, n, reach, True,
                       r2, n)
        if arg < n:
            out[q], last = True, arg
    return out


@njit(cache=True, nogil=True)
def _nearest_in_columns(cloud, original, order, starts, queries, hint, low, size, nx, ny, r,
                        r2, reach):  # pragma: no cover
    n = len(cloud)
    dist = np.full(len(queries), np.inf)
    index = np.full(len(queries), n, np.int64)
    for q in range(len(queries)):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        best, arg = r2, n
        h = hint[q] if len(hint) else -1
        if 0 <= h < n:  # the hint's distance bounds the search (the same arithmetic)
            ex, ey, ez = original[h, 0] - x, original[h, 1] - y, original[h, 2] - z
            d2 = ex * ex + ey * ey + ez * ez
            if d2 < r2:
                best, arg = d2, h
        best, arg = _scan(cloud, order, starts, x, y, z, low, size, nx, ny, r2, n, reach,
                          False, best, arg)
        if arg < n:
            dist[q], index[q] = np.sqrt(best), arg
    return dist, index


@njit(cache=True, nogil=True)
def _insert_column(cloud, order, lo, hi, x, y, z, bd, bi, k):  # pragma: no cover
    """:func:`_knn_in_columns` over one column's points ``lo:hi`` (sorted by height),
    outwards from height ``z`` as :func:`_scan_column`, each way until a point's height
    gap alone exceeds the k-th distance so far: each nearer point goes into the sorted k
    best ``bd, bi`` (squared distances, indices; ties: the lower index first)."""
    mid = _first_at_height(cloud, lo, hi, z)
    for way in range(2):
        start, stop, step = (mid, hi, 1) if way == 0 else (mid - 1, lo - 1, -1)
        for i in range(start, stop, step):
            ez = cloud[i, 2] - z
            worst = bd[k - 1]
            if ez * ez > worst:
                break
            ex, ey = cloud[i, 0] - x, cloud[i, 1] - y
            d2 = ex * ex + ey * ey + ez * ez
            p = order[i]
            if d2 > worst or (d2 == worst and p > bi[k - 1]):
                continue
            s = k - 1  # insertion into the sorted k best
            while s > 0 and (bd[s - 1] > d2 or (bd[s - 1] == d2 and bi[s - 1] > p)):
                bd[s], bi[s] = bd[s - 1], bi[s - 1]
                s -= 1
            bd[s], bi[s] = d2, p


@njit(cache=True, nogil=True)
def _knn_in_columns(cloud, order, starts, queries, low, size, nx, ny, k,
                    bound2):  # pragma: no cover
    """(squared distances, indices) ``(Q, k)`` of each query's ``k`` nearest points closer
    than ``sqrt(bound2)`` (inf: any), nearest first (ties: the lower index first), by rings
    of columns around the query's own: a ring is searched only while a column of it can
    hold a point nearer than the k-th so far, and the search stops once no column outside
    the rings searched can. Slots left empty are (inf, ``n``)."""
    n = len(cloud)
    # an empty slot is (bound2, -1): a point exactly at the bound is no nearer (ties go
    # to the lower index), so only points strictly inside enter
    best = np.full((len(queries), k), bound2)
    arg = np.full((len(queries), k), -1, np.int64)
    for q in range(len(queries)):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        bd, bi = best[q], arg[q]
        cx = int(np.floor((x - low[0]) / size))
        cy = int(np.floor((y - low[1]) / size))
        r = 0
        while True:
            for ix in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
                gx = _gap(x, low[0], ix, size)
                edge_x = ix == cx - r or ix == cx + r
                for iy in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                    if not edge_x and iy != cy - r and iy != cy + r:
                        continue  # inside the ring: searched before
                    gy = _gap(y, low[1], iy, size)
                    worst = bd[k - 1]
                    if gx * gx + gy * gy > worst:
                        continue
                    c = ix * ny + iy
                    _insert_column(cloud, order, starts[c], starts[c + 1], x, y, z, bd, bi,
                                   k)
            # nearest a point outside the rings searched can be: the square's border
            margin = min(x - (low[0] + (cx - r) * size), low[0] + (cx + r + 1) * size - x,
                         y - (low[1] + (cy - r) * size), low[1] + (cy + r + 1) * size - y)
            margin = max(margin - 1e-7, 0.0)
            covers = cx - r <= 0 and cx + r >= nx - 1 and cy - r <= 0 and cy + r >= ny - 1
            if covers or bd[k - 1] <= margin * margin:
                break
            r += 1
        for s in range(k):
            if bi[s] < 0:
                bd[s], bi[s] = np.inf, n
    return best, arg
