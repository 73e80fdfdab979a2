"""HOTA (Luiten et al., IJCV 2021) on the evaluator's similarity (3D IoU by default).

Definitions as in the paper and TrackEval's HOTA metric:

* a global alignment score per (ground-truth id, tracker id) pair,
  ``A = P / (n_gt_id + n_trk_id - P)``, where ``P`` sums, over frames, each
  pair's similarity normalised as ``S_ij / (sum_j S_ij + sum_i S_ij - S_ij)``;
* per frame, a maximum-weight matching of ``A * S`` (Hungarian);
* for every alpha in 0.05, 0.10, ..., 0.95: a match with ``S >= alpha`` is a
  TP; ``DetA = TP / (TP + FN + FP)``; ``AssA`` is the TP-weighted mean of
  ``TPA / (TPA + FNA + FPA)`` over each TP's id pair; ``HOTA = sqrt(DetA *
  AssA)``; ``LocA`` the mean similarity of the TPs;
* the reported values are the means over the 19 alphas.

KITTI's ignore rules are applied the way TrackEval does before HOTA: ignored
ground truth is removed together with the tracker boxes matched to it, and
unmatched tracker boxes that are ignorable (neighbour class, short, DontCare)
are removed. The match used is the CLEAR match at the evaluation's IoU
threshold, for the tracks kept at the chosen score threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowmot.evaluate.clear import ClearEvaluator, solve_component, split_components

ALPHAS = np.arange(1, 20) * 0.05
_EPS = np.finfo(float).eps


@dataclass
class HotaResult:
    """HOTA and its sub-metrics, means over alpha, plus the per-alpha curves."""

    HOTA: float
    DetA: float
    AssA: float
    LocA: float
    DetRe: float
    DetPr: float
    AssRe: float
    AssPr: float
    per_alpha: dict[str, list[float]]


def hota(
    evaluator: ClearEvaluator, kept_tracks: np.ndarray, alphas: np.ndarray = ALPHAS
) -> HotaResult:
    """HOTA for the tracks ``kept_tracks`` (bool per track) of ``evaluator.data``."""
    d = evaluator.data
    kept_tracks = np.asarray(kept_tracks, dtype=bool)
    matched = evaluator.match(kept_tracks)
    present = kept_tracks[d.trk_track]
    trk_matched = np.zeros(len(present), bool)
    trk_matched[evaluator.e_trk[matched]] = True
    to_ignored = np.zeros(len(present), bool)
    ign_pairs = d.gt_ignored[evaluator.e_gt[matched]]
    to_ignored[evaluator.e_trk[matched][ign_pairs]] = True
    keep_trk = present & ~to_ignored & ~(~trk_matched & d.trk_ignorable)
    keep_gt = ~d.gt_ignored
    return hota_from_pairs(
        d.gt_traj, keep_gt, d.trk_track, keep_trk,
        d.edge_gt, d.edge_trk, d.edge_sim, alphas,
    )


def hota_from_pairs(
    gt_id: np.ndarray,
    keep_gt: np.ndarray,
    trk_id: np.ndarray,
    keep_trk: np.ndarray,
    edge_gt: np.ndarray,
    edge_trk: np.ndarray,
    edge_sim: np.ndarray,
    alphas: np.ndarray = ALPHAS,
) -> HotaResult:
    """HOTA from flat boxes and their positive-similarity pairs (same frame only).

    Args:
        gt_id, trk_id: global id per box (disjoint between sequences).
        keep_gt, keep_trk: boxes taking part.
        edge_gt, edge_trk, edge_sim: box pairs with similarity > 0.
    """
    alphas = np.asarray(alphas, dtype=np.float64)
    keep_e = keep_gt[edge_gt] & keep_trk[edge_trk] & (edge_sim > 0)
    e_gt, e_trk, sim = edge_gt[keep_e], edge_trk[keep_e], edge_sim[keep_e]
    n_gt_boxes, n_trk_boxes = int(keep_gt.sum()), int(keep_trk.sum())
    n_gid = int(gt_id.max()) + 1 if len(gt_id) else 0
    n_tid = int(trk_id.max()) + 1 if len(trk_id) else 0
    gt_id_count = np.bincount(gt_id[keep_gt], minlength=n_gid).astype(np.float64)
    trk_id_count = np.bincount(trk_id[keep_trk], minlength=n_tid).astype(np.float64)

    row_sum = np.bincount(e_gt, weights=sim, minlength=len(gt_id))
    col_sum = np.bincount(e_trk, weights=sim, minlength=len(trk_id))
    sim_iou = sim / np.maximum(row_sum[e_gt] + col_sum[e_trk] - sim, _EPS)
    pair_key = gt_id[e_gt] * max(n_tid, 1) + trk_id[e_trk]
    pairs, pair_of_edge = np.unique(pair_key, return_inverse=True)
    pair_gid, pair_tid = pairs // max(n_tid, 1), pairs % max(n_tid, 1)
    potential = np.bincount(pair_of_edge, weights=sim_iou, minlength=len(pairs))
    align = potential / (gt_id_count[pair_gid] + trk_id_count[pair_tid] - potential)
    score = align[pair_of_edge] * sim

    single, multi = split_components(e_gt, e_trk, len(gt_id), len(trk_id))
    chosen = [single] + [
        solve_component(e_gt[c], e_trk[c], -score[c], c, unlisted_cost=0.0) for c in multi
    ]
    m = np.concatenate(chosen) if chosen else np.zeros(0, np.int64)
    m_sim, m_pair = sim[m], pair_of_edge[m]

    out = {k: [] for k in ("HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr")}
    for alpha in alphas:
        ok = m_sim >= alpha - _EPS
        tp = int(ok.sum())
        fn, fp = n_gt_boxes - tp, n_trk_boxes - tp
        counts = np.bincount(m_pair[ok], minlength=len(pairs)).astype(np.float64)
        g_cnt, t_cnt = gt_id_count[pair_gid], trk_id_count[pair_tid]
        ass_a = counts / np.maximum(1.0, g_cnt + t_cnt - counts)
        ass_re = counts / np.maximum(1.0, g_cnt)
        ass_pr = counts / np.maximum(1.0, t_cnt)
        det_a = tp / max(1.0, tp + fn + fp)
        assa = float((counts * ass_a).sum() / max(1.0, tp))
        out["DetA"].append(det_a)
        out["AssA"].append(assa)
        out["AssRe"].append(float((counts * ass_re).sum() / max(1.0, tp)))
        out["AssPr"].append(float((counts * ass_pr).sum() / max(1.0, tp)))
        out["DetRe"].append(tp / max(1.0, tp + fn))
        out["DetPr"].append(tp / max(1.0, tp + fp))
        out["HOTA"].append(float(np.sqrt(det_a * assa)))
        # TrackEval's guard: an alpha without any TP has LocA 1 (kept for comparability)
        out["LocA"].append(float(max(1e-10, m_sim[ok].sum()) / max(1e-10, tp)))
    means = {k: float(np.mean(v)) if len(v) else 0.0 for k, v in out.items()}
    return HotaResult(**means, per_alpha=out)
