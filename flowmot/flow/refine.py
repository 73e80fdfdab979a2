"""Per-object rigid refinement of an ego-compensated FlowNet3D's flow.

Why: after ego compensation a car that drives with the ego (highway traffic) has a
residual of its whole world motion, ~1.5-2.5 m a frame, and the network's residual there
is coarse (on a simulated highway root, moving-point EPE 0.43 m where a nearest neighbour
in the sensor frame gets 0.18 m). Objects are rigid, so each cluster of the ego-moved pc1
is aligned onto pc2 by rigid ICP (yaw + translation) from three starts: no residual
motion (static), the network's mean residual over the cluster, and no motion in the
sensor frame (moving with the ego); every start of every cluster runs in one batch of
icp's ICP. The best fit replaces the network's flow only if

1. it explains pc2 better than the network's own flow does;
2. it beats the static hypothesis by ``min_gain`` and by the factor ``max_ratio`` (a
   cluster whose static fit is already within ``static_fit`` stays as it is);
3. at least ``min_fresh`` of its moved points land on *fresh* pc2 points (no ego-moved pc1
   point within icp's ``inlier_distance``: where moving things arrived), as ``icp``'s rule;
4. where the static hypothesis cannot be scored (it carries the cluster out of pc2's
   field of view, as a guard rail at the cropped view's edge), the network agrees: its
   mean residual reaches ``network_agreement`` of the fit's translation along it. At the
   view's edge a rail piece fits "no motion in the sensor frame" as well as a car does.

Fits are scored by the mean distance of the moved points to pc2, each clipped at
``truncate``, over the points that land inside pc2's azimuth span (the caller's crop).
Clustering and ICP are ``flowmot.flow.icp``'s (its settings, with a wider ICP start).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowmot.flow.base import same_cloud
from flowmot.flow.icp import (
    Columns,
    IcpFlowEstimator,
    IcpSettings,
    unexplained,
    usable_clusters,
)
from flowmot.flow.odometry import cloud_columns


@dataclass(frozen=True)
class RefineSettings:
    """Tuning of :class:`RigidRefiner` (metres unless stated)."""

    truncate: float = 1.0          # fit distances are clipped here
    static_fit: float = 0.05       # clusters whose static fit is this good stay as they are
    min_gain: float = 0.03         # the fit must beat static by this ...
    max_ratio: float = 0.6         # ... and by this factor
    min_fresh: float = 0.3         # share of moved points landing on fresh pc2 points
    network_agreement: float = 0.05  # network residual along the fit's translation, share
    min_visible: float = 0.5       # share of moved points inside pc2's view to score a fit
    max_cluster_points: int = 64   # points per cluster used for fitting (random subset)
    same_start: float = 0.1        # starts closer than this to an earlier one are dropped
    #: icp's clustering (clusters over 12 m, walls and rails, keep the network's flow), and
    #: its rigid ICP with 12 iterations whose match radius starts at two ``hist_bin`` (1 m)
    #: and shrinks to ``inlier_distance``: the network's start can be 0.5-1 m off along a
    #: car's side, where a 0.4 m radius finds no pull along it.
    icp: IcpSettings = field(default_factory=lambda: IcpSettings(
        hist_bin=0.5, icp_iterations=12, max_cluster_extent=12.0))


def azimuth_span(points: np.ndarray) -> tuple[float, float] | None:
    """(min, max) azimuth [rad] of a cloud cropped to a forward view, or None when it spans
    (nearly) the whole turn: every direction counts as seen."""
    if len(points) == 0:
        return None
    az = np.arctan2(points[:, 1], points[:, 0])
    lo, hi = float(az.min()), float(az.max())
    return None if hi - lo > np.deg2rad(350.0) else (lo, hi)


def fit_score(moved: np.ndarray, columns2: Columns, span: tuple[float, float] | None,
              truncate: float, min_visible: float) -> float:
    """Mean clipped distance of ``moved`` points to pc2 (``columns2``: its
    :func:`~flowmot.flow.odometry.cloud_columns`, a k-d tree's distances) over those
    inside pc2's azimuth ``span``; inf if fewer than ``min_visible`` of them (or 3) are
    inside."""
    return float(fit_scores([moved], columns2, span, truncate, min_visible)[0])


def fit_scores(sets: list[np.ndarray], columns2: Columns, span: tuple[float, float] | None,
               truncate: float, min_visible: float) -> np.ndarray:
    """:func:`fit_score` of each point set, with one neighbour query and one azimuth pass
    over all of them (the per-set means are taken over the same values in the same order,
    so each score equals the set's own call)."""
    sizes = [len(m) for m in sets]
    moved = np.concatenate(sets) if sets else np.zeros((0, 3))
    d, _ = columns2.nearest(moved, truncate)
    d = np.minimum(d, truncate)
    ends = np.cumsum(sizes)
    scores = np.empty(len(sets))
    if span is None:
        for k, (start, end) in enumerate(zip(ends - sizes, ends, strict=True)):
            scores[k] = d[start:end].mean()
        return scores
    az = np.arctan2(moved[:, 1], moved[:, 0])
    seen = (az >= span[0]) & (az <= span[1])
    for k, (start, end) in enumerate(zip(ends - sizes, ends, strict=True)):
        mine = seen[start:end]
        scores[k] = np.inf if mine.sum() < max(3, min_visible * len(mine)) \
            else d[start:end][mine].mean()
    return scores


class RigidRefiner:
    """Refines an ego-compensated flow per cluster (module docstring). Keeps only the last
    pair's pc2 and its columns (the next pair's pc1 in a sequence); :attr:`last_clusters`
    and :attr:`last_refined` count the last call's clusters examined and replaced."""

    def __init__(self, settings: RefineSettings | None = None):
        self.settings = settings or RefineSettings()
        self._icp = IcpFlowEstimator(self.settings.icp)  # its batched rigid ICP
        self._last: tuple[np.ndarray, Columns] | None = None  # the last (pc2, its columns)
        self.last_clusters = 0
        self.last_refined = 0

    def clusters(self, warped: np.ndarray, rows: np.ndarray | None) -> list[np.ndarray]:
        """Member rows (ascending) of the clusters of ``warped`` (ego-moved pc1) that hold
        a queried row (every cluster when ``rows`` is None), within icp's
        ``max_cluster_extent``: icp's :func:`~flowmot.flow.icp.usable_clusters` (with
        ``rows`` only the points near them are clustered, so the clusters found are the
        whole cloud's)."""
        return usable_clusters(warped, np.arange(len(warped)), self.settings.icp, rows)[0]

    def fitting_rows(self, members: np.ndarray) -> np.ndarray:
        """The rows of a cluster its fit reads (all, or a seeded random subset of
        ``max_cluster_points``): the only rows of the cluster whose network flow
        :meth:`refine` reads."""
        s = self.settings
        if len(members) <= s.max_cluster_points:
            return members
        rng = np.random.default_rng([s.icp.seed, int(members[0])])
        return np.sort(rng.choice(members, s.max_cluster_points, replace=False))

    def refine(self, pc1: np.ndarray, warped: np.ndarray, pc2: np.ndarray, ego: np.ndarray,
               flow: np.ndarray, clusters: list[np.ndarray],
               columns2: Columns | None = None) -> np.ndarray:
        """``flow`` (pc1's rows, float64 copy returned) with the accepted clusters' rows
        replaced by their rigid flow. ``flow`` must be valid on each cluster's
        :meth:`fitting_rows`; other rows are passed through. ``columns2``: pc2's
        :func:`~flowmot.flow.odometry.cloud_columns` when the caller has them (built here
        otherwise): every neighbour query of pc2 is asked of them (a k-d tree's answers).
        The ICP of every start of every cluster runs as one batch, and the fits of all
        clusters are scored with one neighbour query per stage."""
        s = self.settings
        flow = np.array(flow, np.float64)
        self.last_clusters, self.last_refined = len(clusters), 0
        columns2 = cloud_columns(pc2) if columns2 is None else columns2
        last, self._last = self._last, (pc2, columns2)
        span = azimuth_span(pc2)
        picks = [self.fitting_rows(m) for m in clusters]
        subs = [warped[p] for p in picks]
        networks = [pc1[p] + flow[p] for p in picks]
        scores = fit_scores(subs + networks, columns2, span, s.truncate, s.min_visible)
        cases = [c for c in (self._case(pc1[p], m, sub, net, static, network)
                             for p, m, sub, net, static, network
                             in zip(picks, clusters, subs, networks, scores[:len(picks)],
                                    scores[len(picks):], strict=True))
                 if c is not None]
        if not cases:
            return flow
        owner = np.concatenate([np.full(len(c["starts"]), k) for k, c in enumerate(cases)])
        padded = np.stack([cases[k]["sub"] for k in owner])
        valid = np.stack([cases[k]["valid"] for k in owner])
        rot, trans = self._icp._icp_from(padded, valid, pc2,
                                         np.concatenate([c["starts"] for c in cases]),
                                         columns2)
        moved = []  # each start's moved subset, per cluster as one stacked product
        for k, case in enumerate(cases):
            mine = owner == k
            moved += list(case["sub"][:case["n"]] @ rot[mine].transpose(0, 2, 1)
                          + trans[mine][:, None])
        fitted = fit_scores(moved, columns2, span, s.truncate, s.min_visible)
        columns1 = None  # pc1's columns for the fresh test: the last pc2's in a sequence
        for k, case in enumerate(cases):
            mine = np.flatnonzero(owner == k)
            fit = self._accept(case, rot[mine], trans[mine], [moved[i] for i in mine],
                               fitted[mine], columns2)
            if fit is None:
                continue
            r, t, landing = fit
            if columns1 is None:
                columns1 = last[1] if last is not None and same_cloud(last[0], pc1) \
                    else cloud_columns(pc1)
            # fresh: no ego-moved pc1 point within inlier_distance (icp's test)
            if unexplained(pc2[landing], ego, columns1,
                           s.icp.inlier_distance).mean() < s.min_fresh:
                continue
            members = case["members"]
            flow[members] = warped[members] @ r.T + t - pc1[members]
            self.last_refined += 1
        return flow

    def _case(self, pc1_pick: np.ndarray, members: np.ndarray, sub: np.ndarray,
              network: np.ndarray, static: float, network_score: float) -> dict | None:
        """One cluster's fitting subset ``sub`` (ego-moved, padded to
        ``max_cluster_points``), its static and network scores and its ICP starts; None
        when its static fit is already good."""
        s = self.settings
        if static < s.static_fit:
            return None
        starts = [np.zeros(3)]
        for t in ((network - sub).mean(0), (pc1_pick - sub).mean(0)):
            if min(np.linalg.norm(t - u) for u in starts) >= s.same_start:
                starts.append(t)
        padded = np.zeros((s.max_cluster_points, 3))
        padded[:len(sub)] = sub
        return {"members": members, "sub": padded, "valid": np.arange(len(padded)) < len(sub),
                "n": len(sub), "static": static, "starts": np.array(starts),
                "network": network_score, "residual": (network - sub).mean(0)}

    def _accept(self, case: dict, rot: np.ndarray, trans: np.ndarray,
                moved: list[np.ndarray], scores: np.ndarray,
                columns2: Columns) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(rot, trans, pc2 rows its moved subset lands on) of a cluster's best fit among
        its starts' ICP results (``moved`` subsets, fit ``scores``) when it passes rules 1,
        2 and 4, else None."""
        s = self.settings
        sub = case["sub"][:case["n"]]
        best = int(np.argmin(scores))  # the first of equal scores
        fitted, static = scores[best], case["static"]
        if not (fitted < case["network"] and fitted < static - s.min_gain
                and fitted < s.max_ratio * static):
            return None  # inf static passes: rule 4 decides below
        if not np.isfinite(static):
            shift = moved[best].mean(0) - sub.mean(0)
            if case["residual"] @ shift < s.network_agreement * (shift @ shift):
                return None
        _, landing = columns2.knn(moved[best], k=1)
        return rot[best], trans[best], landing
