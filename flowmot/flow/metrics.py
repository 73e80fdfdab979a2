"""Scene-flow metrics with HPLFlowNet's definitions (the ones most papers report).

Per point: ``err = ||pred - gt||`` [m] and ``rel = err / ||gt||``.

* EPE3D: mean err [m].
* Acc3DS (strict): fraction with err < 0.05 or rel < 0.05.
* Acc3DR (relaxed): fraction with err < 0.1 or rel < 0.1.
* Outliers: fraction with err > 0.3 or rel > 0.1.

Comparisons are strict. A point with zero true flow has rel = inf (0/0 counts as inf too),
so only the absolute thresholds apply to it. Over several pairs the metrics are pooled over
points (every point weighs the same), not averaged per pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METRIC_NAMES = ("EPE3D", "Acc3DS", "Acc3DR", "Outliers")


def point_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(err, rel) per point for (N, 3) predicted and true flows."""
    err = np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(gt, np.float64), axis=1)
    norm = np.linalg.norm(np.asarray(gt, np.float64), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(norm > 0, err / np.where(norm > 0, norm, 1.0), np.inf)
    return err, rel


@dataclass
class FlowMetrics:
    """Running sums for pooled metrics; ``add`` pairs, read ``as_dict``."""

    n: int = 0
    sum_err: float = 0.0
    n_strict: int = 0
    n_relax: int = 0
    n_outlier: int = 0

    def add(self, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> None:
        err, rel = point_errors(pred, gt)
        if mask is not None:
            err, rel = err[mask], rel[mask]
        self.add_errors(err, rel)

    def add_errors(self, err: np.ndarray, rel: np.ndarray) -> None:
        """Pool points whose ``(err, rel)`` come from :func:`point_errors`."""
        self.n += len(err)
        self.sum_err += float(err.sum())
        self.n_strict += int(((err < 0.05) | (rel < 0.05)).sum())
        self.n_relax += int(((err < 0.1) | (rel < 0.1)).sum())
        self.n_outlier += int(((err > 0.3) | (rel > 0.1)).sum())

    def as_dict(self) -> dict:
        """Metrics as fractions (NaN when there are no points) plus the point count."""
        if self.n == 0:
            return {"EPE3D": float("nan"), "Acc3DS": float("nan"), "Acc3DR": float("nan"),
                    "Outliers": float("nan"), "points": 0}
        n = self.n
        return {"EPE3D": self.sum_err / n, "Acc3DS": self.n_strict / n,
                "Acc3DR": self.n_relax / n, "Outliers": self.n_outlier / n, "points": n}


def flow_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """Metrics of one set of points (see module docstring)."""
    m = FlowMetrics()
    m.add(pred, gt, mask)
    return m.as_dict()


class SplitMetrics:
    """All / moving / static metrics accumulated over pairs."""

    def __init__(self):
        self.all, self.moving, self.static = FlowMetrics(), FlowMetrics(), FlowMetrics()

    def add(self, pred: np.ndarray, gt: np.ndarray, moving: np.ndarray | None) -> None:
        err, rel = point_errors(pred, gt)
        self.all.add_errors(err, rel)
        if moving is not None:
            self.moving.add_errors(err[moving], rel[moving])
            self.static.add_errors(err[~moving], rel[~moving])

    def as_dict(self) -> dict:
        return {"all": self.all.as_dict(), "moving": self.moving.as_dict(),
                "static": self.static.as_dict()}
