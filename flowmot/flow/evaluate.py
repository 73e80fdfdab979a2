"""Evaluate a scene-flow estimator over a root's pair files (used by ``flowmot eval-flow``).

Each pair goes through FlowMOT's input preprocessing (:func:`flowmot.flow.data.prepare_pair`:
expanded FoV, ground dropped), the estimator sees the remaining pc1/pc2, and metrics are
pooled over those (non-ground, in-view) pc1 points, also split into moving and static.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from flowmot.flow.data import load_pair, pair_files, prepare_pair, true_ego_pose
from flowmot.flow.estimators import Estimator, TruthEstimator
from flowmot.flow.metrics import Av2Metrics, SplitMetrics


def evaluate_estimator(estimator: Estimator, root: str | Path, split: str = "val",
                       max_pairs: int = 0, margin_deg: float = 10.0,
                       progress: bool = True) -> dict:
    """Metrics dict: the architecture doc's flat keys (all points), "moving", "static",
    "av2" (three-way and bucketed EPE), "identity_mean" (the identity test) and timing."""
    files = pair_files(root, split)
    if max_pairs > 0:
        files = files[:max_pairs]
    acc = SplitMetrics()
    av2 = Av2Metrics()
    seconds = 0.0
    identity = halves = first_cloud = None
    for path in tqdm(files, desc=f"eval-flow {estimator.cache_key}", disable=not progress,
                     leave=False):
        pair = load_pair(path)
        item = prepare_pair(pair, margin_deg=margin_deg)
        pose = true_ego_pose(pair)
        if isinstance(estimator, TruthEstimator):
            estimator.provide(item.pc1, item.flow)
        t0 = time.perf_counter()
        pred = estimator.estimate(item.pc1, item.pc2)
        seconds += time.perf_counter() - t0
        acc.add(pred, item.flow, item.moving)
        ego_flow = item.pc1 @ pose[:3, :3].T + pose[:3, 3] - item.pc1
        fg = item.instance >= 0 if item.instance is not None else (
            item.moving if item.moving is not None else np.zeros(len(pred), bool))
        av2.add(pred, item.flow, ego_flow, fg)
        if first_cloud is None:
            first_cloud = item.pc1
    if first_cloud is not None and not isinstance(estimator, TruthEstimator):
        # Identity test: the first pair's pc1 against itself (true flow 0). After the
        # pairs: a stateful estimator (the odometry) would take the test's clouds for a
        # step of its sequence.
        from flowmot.flow.realcheck import identity_flow, identity_resampled_flow
        identity = identity_flow(estimator, first_cloud)
        halves = identity_resampled_flow(estimator, first_cloud)
    res = acc.as_dict()
    out = {"estimator": estimator.cache_key.split("-")[0], "cache_key": estimator.cache_key,
           "pairs": len(files), **{k: res["all"][k] for k in ("EPE3D", "Acc3DS", "Acc3DR",
                                                                "Outliers")},
           "points": res["all"]["points"], "moving": res["moving"], "static": res["static"],
           "av2": av2.as_dict(), "identity_mean": identity,
           "identity_resampled_mean": halves,
           "seconds_per_pair": seconds / max(1, len(files))}
    return out


def format_table(results: list[dict]) -> str:
    """Human-readable table (EPE in metres, rates in percent) of one or more results."""
    head = (f"{'estimator':<12}{'subset':<8}{'EPE3D[m]':>10}{'Acc3DS%':>9}{'Acc3DR%':>9}"
            f"{'Outl.%':>8}{'points':>10}")
    lines = [head, "-" * len(head)]
    for r in results:
        for subset, m in (("all", r), ("moving", r["moving"]), ("static", r["static"])):
            if not m.get("points"):
                continue
            lines.append(f"{r['estimator']:<12}{subset:<8}{m['EPE3D']:>10.4f}"
                         f"{100 * m['Acc3DS']:>9.2f}{100 * m['Acc3DR']:>9.2f}"
                         f"{100 * m['Outliers']:>8.2f}{m['points']:>10d}")
    for r in results:
        a = r.get("av2")
        if a:
            lines.append(f"{r['estimator']:<12}AV2: three-way EPE {a['EPE_threeway']:.4f} m "
                         f"(FD {a['EPE_FD']:.4f}, FS {a['EPE_FS']:.4f}, BS {a['EPE_BS']:.4f}); "
                         f"bucketed: static {a['bucketed_static_EPE']:.4f} m, dynamic "
                         f"normalised {a['bucketed_dynamic_normalized']:.4f}")
        if r.get("identity_mean") is not None:
            lines.append(f"{r['estimator']:<12}identity test (a cloud against itself): "
                         f"mean |flow| {r['identity_mean']:.4f} m; one half against the other "
                         f"{r['identity_resampled_mean']:.4f} m")
    return "\n".join(lines)
