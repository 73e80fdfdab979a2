"""CLEAR-style counts (KITTI devkit rules, as AB3DMOT uses them) for one set of kept tracks.

Per frame the ground truth and the tracker boxes are matched by the Hungarian
method on cost ``1 - IoU``, pairs with ``1 - IoU > 1 - threshold`` being
forbidden. A full-frame assignment with forbidden pairs priced prohibitively
is a maximum-cardinality, minimum-cost matching of the allowed pairs, so it
splits into the connected components of the allowed-pair graph: a component
with a single pair needs no solver, and each larger one is solved with
``scipy.optimize.linear_sum_assignment`` once per distinct subset of its
tracker boxes that a score threshold leaves in (cached across the sweep).

Accounting (``docs/evaluation.md``): TP counts every match, including matches
to ignored ground truth (as the original does for MOTP, recall, precision and
the sweep); FN counts unmatched ground truth that is not ignored; FP counts
unmatched tracker boxes that are not ignorable; ``n_gt`` counts ground truth
that is not ignored. IDS and FRAG follow the devkit's per-trajectory rules.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from flowmot.evaluate.data import FlatData

FORBIDDEN_COST = 1e9


def split_components(
    e_gt: np.ndarray, e_trk: np.ndarray, n_gt: int, n_trk: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split the pairs of a bipartite graph into connected components.

    Returns:
        ``(single, multi)``: indices of the pairs that form a component alone,
        and one index array per component with two or more pairs.
    """
    n_e = len(e_gt)
    if n_e == 0:
        return np.zeros(0, np.int64), []
    graph = coo_matrix((np.ones(n_e), (e_gt, n_gt + e_trk)), shape=(n_gt + n_trk,) * 2)
    _, labels = connected_components(graph, directed=False)
    edge_comp = labels[e_gt]
    single = np.bincount(edge_comp)[edge_comp] == 1
    multi = np.flatnonzero(~single)
    order = multi[np.argsort(edge_comp[multi], kind="stable")]
    splits = np.flatnonzero(np.diff(edge_comp[order])) + 1
    return np.flatnonzero(single), [e for e in np.split(order, splits) if len(e)]


def solve_component(
    rows: np.ndarray,
    cols: np.ndarray,
    cost: np.ndarray,
    labels: np.ndarray,
    unlisted_cost: float = FORBIDDEN_COST,
) -> np.ndarray:
    """Minimum-cost assignment over the pairs ``(rows[i], cols[i])`` with ``cost[i]``.

    Unlisted pairs cost ``unlisted_cost``: prohibitive by default (a maximum
    matching of the listed pairs, then the cheapest), or 0 for a pure
    maximum-weight matching with negative costs. Returns the ``labels`` of the
    chosen listed pairs.
    """
    r_ids, ri = np.unique(rows, return_inverse=True)
    c_ids, ci = np.unique(cols, return_inverse=True)
    matrix = np.full((len(r_ids), len(c_ids)), float(unlisted_cost))
    matrix[ri, ci] = cost
    lookup = np.full(matrix.shape, -1, dtype=np.int64)
    lookup[ri, ci] = np.arange(len(rows))
    picked = lookup[linear_sum_assignment(matrix)]
    return labels[picked[picked >= 0]]


@dataclass
class ClearResult:
    """Counts and rates for one set of kept tracks (rates are fractions)."""

    TP: int
    FP: int
    FN: int
    IDS: int
    FRAG: int
    n_gt: int
    ignored_TP: int
    MT: int
    PT: int
    ML: int
    n_trajectories: int
    iou_sum: float
    n_frames: int

    @property
    def MOTA(self) -> float:
        return 1.0 - (self.FN + self.FP + self.IDS) / self.n_gt if self.n_gt else 0.0

    @property
    def MODA(self) -> float:
        return 1.0 - (self.FN + self.FP) / self.n_gt if self.n_gt else 0.0

    @property
    def MOTP(self) -> float:
        """Mean IoU over all matches (0 when there is none; the original gives inf)."""
        return self.iou_sum / self.TP if self.TP else 0.0

    @property
    def recall(self) -> float:
        return self.TP / (self.TP + self.FN) if self.TP + self.FN and self.TP + self.FP else 0.0

    @property
    def precision(self) -> float:
        return self.TP / (self.TP + self.FP) if self.TP + self.FP and self.TP + self.FN else 0.0

    @property
    def FAR(self) -> float:
        """False positives per frame."""
        return self.FP / self.n_frames if self.n_frames else 0.0

    @property
    def MT_ratio(self) -> float:
        return self.MT / self.n_trajectories if self.n_trajectories else 0.0

    @property
    def ML_ratio(self) -> float:
        return self.ML / self.n_trajectories if self.n_trajectories else 0.0

    def smota(self, recall: float) -> float:
        """Scaled MOTA at a target recall (AB3DMOT's formula, clipped to [0, 1])."""
        if self.n_gt == 0 or recall <= 0:
            return 0.0
        value = 1.0 - (self.IDS + self.FP + self.FN - (1.0 - recall) * self.n_gt) / (
            recall * self.n_gt
        )
        return float(min(1.0, max(0.0, value)))


class ClearEvaluator:
    """Matches and counts for any subset of tracks, sharing work across subsets.

    Args:
        data: the flattened records.
        iou_threshold: a pair may match when ``1 - IoU <= 1 - iou_threshold``.
    """

    def __init__(self, data: FlatData, iou_threshold: float):
        self.data = data
        self.iou_threshold = float(iou_threshold)
        allowed = (1.0 - data.edge_sim) <= (1.0 - self.iou_threshold)
        self.e_gt = data.edge_gt[allowed]
        self.e_trk = data.edge_trk[allowed]
        self.e_sim = data.edge_sim[allowed]
        self._components()
        self._trajectories()
        self._cache: dict[tuple[int, bytes], np.ndarray] = {}

    # -- set-up, once ------------------------------------------------------------------
    def _components(self) -> None:
        self.single_edges, self.multi_components = split_components(
            self.e_gt, self.e_trk, len(self.data.gt_ignored), len(self.data.trk_track)
        )

    def _trajectories(self) -> None:
        d = self.data
        self.order = np.lexsort((d.gt_frame, d.gt_traj))
        traj = d.gt_traj[self.order]
        n = len(traj)
        self.first = np.ones(n, bool)
        self.last = np.ones(n, bool)
        if n:
            self.first[1:] = traj[1:] != traj[:-1]
            self.last[:-1] = traj[1:] != traj[:-1]
        self.sorted_traj = traj
        self.sorted_ign = d.gt_ignored[self.order]

    # -- per subset of tracks ------------------------------------------------------------
    def match(self, kept_tracks: np.ndarray) -> np.ndarray:
        """Matched edge indices (into the allowed edges) when only ``kept_tracks`` remain.

        Args:
            kept_tracks: ``(n_tracks,)`` bool, the tracks left in.
        """
        present = kept_tracks[self.data.trk_track]
        chosen = [self.single_edges[present[self.e_trk[self.single_edges]]]]
        for c, edges in enumerate(self.multi_components):
            mask = present[self.e_trk[edges]]
            if not mask.any():
                continue
            key = (c, np.packbits(mask).tobytes())
            hit = self._cache.get(key)
            if hit is None:
                hit = self._solve(edges[mask])
                self._cache[key] = hit
            chosen.append(hit)
        return np.concatenate(chosen)

    def _solve(self, edges: np.ndarray) -> np.ndarray:
        return solve_component(self.e_gt[edges], self.e_trk[edges], 1.0 - self.e_sim[edges],
                               edges)

    def evaluate(self, kept_tracks: np.ndarray, valid: np.ndarray | None = None) -> ClearResult:
        """Counts when every track with ``kept_tracks[track]`` False is removed entirely.

        Args:
            kept_tracks: ``(n_tracks,)`` bool, the tracks left in.
            valid: optional ``(n_trk_boxes,)`` bool, updated in place: the boxes
                matched in an earlier pass. Such a box is never ignorable again
                (AB3DMOT's never-reset ``valid`` flag); None: every pass fresh.
        """
        d = self.data
        kept_tracks = np.asarray(kept_tracks, dtype=bool)
        matched_edges = self.match(kept_tracks)
        present = kept_tracks[d.trk_track]
        gt_match = np.full(len(d.gt_ignored), -1, dtype=np.int64)
        gt_match[self.e_gt[matched_edges]] = self.e_trk[matched_edges]
        trk_matched = np.zeros(len(d.trk_track), bool)
        trk_matched[self.e_trk[matched_edges]] = True
        ignorable = d.trk_ignorable if valid is None else d.trk_ignorable & ~valid

        tp = len(matched_edges)
        ignored_tp = int(np.count_nonzero(d.gt_ignored[self.e_gt[matched_edges]]))
        fn = int(np.count_nonzero((gt_match < 0) & ~d.gt_ignored))
        fp = int(np.count_nonzero(present & ~trk_matched & ~ignorable))
        if valid is not None:
            valid |= trk_matched
        track_of_gt = np.full(len(gt_match), -1, dtype=np.int64)
        track_of_gt[self.e_gt[matched_edges]] = d.trk_track[self.e_trk[matched_edges]]
        ids, frag, mt, pt, ml, n_traj = self._id_counts(track_of_gt[self.order])
        return ClearResult(
            TP=tp, FP=fp, FN=fn, IDS=ids, FRAG=frag, n_gt=d.n_gt, ignored_TP=ignored_tp,
            MT=mt, PT=pt, ML=ml, n_trajectories=n_traj,
            iou_sum=self._iou_sum(matched_edges), n_frames=d.n_frames,
        )

    def _iou_sum(self, edges: np.ndarray) -> float:
        """Sum of the matches' IoU as the devkit forms it: ``1 - (1 - IoU)`` per match,
        added left to right in ground-truth order (sequence, frame, row)."""
        if len(edges) == 0:
            return 0.0
        ordered = edges[np.argsort(self.e_gt[edges], kind="stable")]
        return float(np.cumsum(1.0 - (1.0 - self.e_sim[ordered]))[-1])

    def _id_counts(self, g: np.ndarray) -> tuple[int, int, int, int, int, int]:
        """IDS, FRAG, MT, PT, ML, counted trajectories, with the devkit's rules.

        ``g`` is the matched track per ground-truth box, trajectory by trajectory
        in frame order (-1 unmatched). ``last_id`` is the last matched track, set
        to -1 by an ignored frame, initialised with the first frame's value.
        """
        n = len(g)
        if n == 0:
            return 0, 0, 0, 0, 0, 0
        first, last, ign, traj = self.first, self.last, self.sorted_ign, self.sorted_traj
        idx = np.arange(n)
        event = first | ign | (g >= 0)
        value = np.where(first, g, np.where(ign, -1, g))
        last_id_after = value[np.maximum.accumulate(np.where(event, idx, 0))]
        prev_last = np.empty(n, np.int64)
        prev_last[0] = -1
        prev_last[1:] = last_id_after[:-1]
        g_prev = np.empty(n, np.int64)
        g_prev[0] = -1
        g_prev[1:] = g[:-1]
        g_next = np.empty(n, np.int64)
        g_next[-1] = -1
        g_next[:-1] = g[1:]
        live = ~first & ~ign & (g >= 0)
        ids = live & (prev_last != g) & (prev_last >= 0) & (g_prev >= 0)
        frag_inner = live & ~last & (g_prev != g) & (prev_last >= 0) & (g_next >= 0)
        frag_last = live & last & (g_prev != g)

        n_traj_all = int(traj[-1]) + 1 if n else 0
        length = np.bincount(traj, minlength=n_traj_all)
        n_ign = np.bincount(traj, weights=ign, minlength=n_traj_all)
        any_match = np.bincount(traj, weights=g >= 0, minlength=n_traj_all) > 0
        tracked = np.bincount(traj, weights=(first & (g >= 0)) | live, minlength=n_traj_all)
        exists = length > 0
        counted = exists & (n_ign < length)
        ratio = tracked / np.maximum(length - n_ign, 1)
        ml_all_unmatched = counted & ~any_match
        rest = counted & any_match
        mt = int(np.count_nonzero(rest & (ratio > 0.8)))
        ml = int(np.count_nonzero(ml_all_unmatched) + np.count_nonzero(rest & (ratio < 0.2)))
        pt = int(np.count_nonzero(rest & (ratio >= 0.2) & (ratio <= 0.8)))
        return (int(ids.sum()), int((frag_inner | frag_last).sum()), mt, pt, ml,
                int(counted.sum()))
