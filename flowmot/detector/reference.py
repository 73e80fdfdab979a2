"""The reference statistics of PointRCNN on the KITTI tracking training sequences.

Measured on the PointRCNN detections that AB3DMOT distributes for the ten KITTI tracking
training sequences of the standard split (10 Hz), in the shape
:func:`flowmot.detector.stats.statistics` returns, so tests, the calibration of the default
preset and docs/detector.md compare against one table. None where the reference has "–".
"""

from __future__ import annotations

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
    },
}
