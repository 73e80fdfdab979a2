"""The reference statistics of PointRCNN on the KITTI tracking training sequences.

Measured on the PointRCNN detections that AB3DMOT distributes for the ten KITTI tracking
training sequences of the standard split (10 Hz): the detection statistics and, under
``"tracking"``, those that bear on tracking (miss placement, TP IoU quantiles, scores, FP
structure, error memory), in the shape
:func:`flowmot.detector.stats.statistics` returns, so tests, the calibration of the default
preset and docs/detector.md compare against one table. None where the reference has "–".
"""

from __future__ import annotations


def _tracking(misses: tuple, gaps: float, iou: tuple, scores: tuple, near: float,
              chains: tuple, lag1: tuple, memory: tuple | None = None) -> dict:
    """The tracking statistics in :func:`flowmot.detector.stats.tracking_statistics`'s shape
    (the error memory beyond lag 1 was measured for Car only)."""
    out = {"misses": {"head": misses[0], "mid": misses[1], "tail": misses[2],
                      "mid_gaps_per_100": gaps},
           "tp_iou": {"p10": iou[0], "median": iou[1]},
           "scores": {"auc": scores[0], "fp_above_tp_median": scores[1]},
           "fp": {"near_objects": near, "chain_mean": chains[0], "chain_share_ge3": chains[1]},
           "memory": {"lag1": {"yaw": lag1[0], "dw": lag1[1], "dh": lag1[2]}}}
    if memory is not None:
        radial, lateral, dw10, share = memory
        out["memory"].update(radial=list(radial), lateral=list(lateral), dw_lag10=dw10,
                             per_track_share=dict(zip(("radial", "lateral", "dl", "dw"), share,
                                                      strict=True)))
    return out


REFERENCE: dict[str, dict] = {
    "Car": {
        "labels": 17750, "tp": 15574, "recall": 0.877,
        "recall_by_range": [.92, .98, .95, .92, .88, .67, .16],
        "recall_by_occlusion": [.95, .88, .73, .70],
        "miss_runs": {"mean": 3.35, "median": 2, "share_ge3": 0.33, "share_ge10": 0.06},
        "error_std": {"dx": 0.175, "dy": 0.096, "yaw": 0.057},
        "error_std_by_range": {"0-20": {"dx": 0.117, "dy": 0.052},
                               "20-40": {"dx": 0.169, "dy": 0.078},
                               "40-80": {"dx": 0.235, "dy": 0.149}},
        "mean_iou": 0.793, "share_iou_ge_0.7": 0.841, "yaw_flips": 0.032,
        "lag1": {"dx": 0.69, "dy": 0.54, "dl": 0.77},
        "fp_per_frame": 3.04, "precision": 0.556, "fp_persistence": 0.44,
        "score_tp": [8.52, 3.81], "score_fp": [1.71, 2.63],
        "tracking": _tracking((.28, .56, .16), 2.16, (.653, .817), (.918, .032), .006,
                              (1.80, .113), (.34, .92, .79),
                              ((.70, .62, .49, .40), (.52, .42, .29, .20), .88,
                               (.28, .18, .58, .87))),
    },
    "Pedestrian": {
        "labels": 1346, "tp": 1035, "recall": 0.769,
        "recall_by_range": [.92, .91, .59, .32, .14, .00, None],
        "recall_by_occlusion": [.88, .67, .35, .20],
        "miss_runs": {"mean": 4.09, "median": 2, "share_ge3": 0.36, "share_ge10": 0.09},
        "error_std": {"dx": 0.079, "dy": 0.054, "yaw": 0.180},
        "error_std_by_range": {"0-20": {"dx": 0.074, "dy": 0.052},
                               "20-40": {"dx": 0.092, "dy": 0.058},
                               "40-80": {"dx": 0.125, "dy": 0.061}},
        "mean_iou": 0.555, "share_iou_ge_0.7": 0.144, "yaw_flips": 0.051,
        "lag1": {"dx": 0.81, "dy": 0.66, "dl": 0.92},
        "fp_per_frame": 1.37, "precision": 0.156, "fp_persistence": 0.17,
        "score_tp": [3.81, 1.56], "score_fp": [0.33, 1.08],
        "tracking": _tracking((.17, .72, .11), 3.86, (.399, .563), (.939, .008), .013,
                              (1.20, .032), (.45, .96, .82)),
    },
    "Cyclist": {
        "labels": 529, "tp": 379, "recall": 0.716,
        "recall_by_range": [.99, .99, .76, .40, .11, .00, None],
        "recall_by_occlusion": [.71, .80, .39, None],
        "miss_runs": {"mean": 5.56, "median": 2, "share_ge3": 0.37, "share_ge10": 0.15},
        "error_std": {"dx": 0.076, "dy": 0.058, "yaw": 0.093},
        "error_std_by_range": {"0-20": {"dx": 0.054, "dy": 0.036},
                               "20-40": {"dx": 0.092, "dy": 0.079},
                               "40-80": {"dx": 0.232, "dy": 0.035}},
        "mean_iou": 0.636, "share_iou_ge_0.7": 0.296, "yaw_flips": 0.000,
        "lag1": {"dx": 0.60, "dy": 0.49, "dl": 0.88},
        "fp_per_frame": 0.51, "precision": 0.154, "fp_persistence": 0.18,
        "score_tp": [4.52, 2.68], "score_fp": [0.48, 1.38],
        "tracking": _tracking((.34, .53, .13), 3.97, (.512, .663), (.895, .012), .001,
                              (1.21, .040), (.42, .96, .85)),
    },
}


def _cell(ab3dmot: tuple, flowmot: tuple) -> dict[str, dict[str, float | None]]:
    keys = ("sAMOTA", "MOTA", "FRAG", "IDS", "FP", "FN")
    return {"ab3dmot": dict(zip(keys, ab3dmot, strict=True)),
            "flowmot": dict(zip(keys, flowmot + (None, None), strict=True))}


#: How the real PointRCNN detections track on the same ten sequences (10 Hz, AB3DMOT and
#: FlowMOT on its constant-velocity fallback, no scans; AB3DMOT's evaluation script):
#: (class, IoU threshold) -> tracker -> sAMOTA and MOTA [%], FRAG, IDS, FP, FN (FlowMOT's
#: FP and FN were not recorded).
TRACKING_REFERENCE: dict[tuple[str, float], dict[str, dict[str, float | None]]] = {
    ("Car", 0.25): _cell((87.72, 78.59, 34, 0, 715, 2644), (85.87, 76.68, 28, 0)),
    ("Car", 0.7): _cell((66.60, 55.48, 293, 0, 2170, 4815), (68.51, 57.10, 333, 0)),
    ("Pedestrian", 0.25): _cell((66.72, 62.71, 8, 0, 11, 482), (66.49, 63.31, 10, 0)),
    ("Cyclist", 0.25): _cell((49.09, 32.49, 0, 0, 40, 305), (49.41, 32.68, 0, 0)),
}
