"""Scene-flow metrics with HPLFlowNet's definitions (the ones most papers report).

Per point: ``err = ||pred - gt||`` [m] and ``rel = err / ||gt||``.

* EPE3D: mean err [m].
* Acc3DS (strict): fraction with err < 0.05 or rel < 0.05.
* Acc3DR (relaxed): fraction with err < 0.1 or rel < 0.1.
* Outliers: fraction with err > 0.3 or rel > 0.1.

**Outliers is degenerate for small flows**: with rel = err / |gt|, a point whose true
flow is a few centimetres (a static point seen from a creeping or stopped ego, ~all of a
real street at a red light) is an outlier for an error of a few millimetres, so Outliers
reads ~100 % for any estimator there; use the Argoverse 2 metrics below instead.

Argoverse 2 scene-flow challenge metrics (:class:`Av2Metrics`), on the *ego-compensated*
motion (flow minus the ego-motion flow; EPE itself is the same either way):

* **Three-way EPE**: the mean of the EPE of foreground-dynamic (object points moving
  faster than 0.05 m a frame, 0.5 m/s at 10 Hz), foreground-static and background-static
  points (background: points of no object).
* **Dynamic-normalised (bucketed) EPE** after Khatri et al. 2024 ("I Can't Believe It's
  Not Scene Flow!", ``bucketed-scene-flow-eval``): points are put in 51 speed buckets
  (edges ``linspace(0, 1, 50)`` m a frame, then inf) per class (here: foreground /
  background); per class the static EPE is the first bucket's EPE and the dynamic error
  the mean over the other buckets of (bucket EPE / bucket mean speed); the reported
  figures are their means over classes.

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


#: Foreground points at least this fast [m a frame] are dynamic (0.5 m/s at 10 Hz, AV2's).
AV2_DYNAMIC = 0.05
#: Bucket edges of the bucketed EPE [m a frame], as bucketed-scene-flow-eval's defaults.
BUCKET_EDGES = np.concatenate([np.linspace(0.0, 1.0, 50), [np.inf]])


class Av2Metrics:
    """Argoverse 2 three-way EPE and dynamic-normalised bucketed EPE, pooled over pairs.

    ``add(pred, gt, ego_flow, foreground)``: flows (N, 3) in the sensor frame, the
    ego-motion flow of the same points, and the object mask. Speeds and classes come from
    the ego-compensated truth ``gt - ego_flow``.
    """

    CLASSES = ("background", "foreground")

    def __init__(self):
        nb = len(BUCKET_EDGES) - 1
        self.sum_err = np.zeros((2, nb))
        self.sum_speed = np.zeros((2, nb))
        self.count = np.zeros((2, nb), dtype=np.int64)
        self.three = {k: FlowMetrics() for k in ("FD", "FS", "BS")}

    def add(self, pred: np.ndarray, gt: np.ndarray, ego_flow: np.ndarray,
            foreground: np.ndarray) -> None:
        err, rel = point_errors(pred, gt)
        speed = np.linalg.norm(np.asarray(gt, np.float64) - ego_flow, axis=1)
        fg = np.asarray(foreground, bool)
        dyn = speed >= AV2_DYNAMIC
        for key, mask in (("FD", fg & dyn), ("FS", fg & ~dyn), ("BS", ~fg)):
            self.three[key].add_errors(err[mask], rel[mask])
        bucket = np.clip(np.searchsorted(BUCKET_EDGES, speed, side="right") - 1, 0,
                         len(BUCKET_EDGES) - 2)
        for c, mask in enumerate((~fg, fg)):
            np.add.at(self.sum_err[c], bucket[mask], err[mask])
            np.add.at(self.sum_speed[c], bucket[mask], speed[mask])
            np.add.at(self.count[c], bucket[mask], 1)

    def as_dict(self) -> dict:
        """``EPE_FD``, ``EPE_FS``, ``EPE_BS``, ``EPE_threeway`` (mean of the available
        three), ``bucketed_static_EPE``, ``bucketed_dynamic_normalized`` (means over classes)
        and per class ``bucketed_per_class``; NaN where there are no points."""
        out = {f"EPE_{k}": m.as_dict()["EPE3D"] for k, m in self.three.items()}
        vals = [out[f"EPE_{k}"] for k in ("FD", "FS", "BS")]
        finite = [v for v in vals if np.isfinite(v)]
        out["EPE_threeway"] = float(np.mean(finite)) if finite else float("nan")
        per_class = {}
        with np.errstate(invalid="ignore", divide="ignore"):
            epe = np.where(self.count > 0, self.sum_err / np.maximum(self.count, 1), np.nan)
            spd = np.where(self.count > 0, self.sum_speed / np.maximum(self.count, 1), np.nan)
            norm = epe[:, 1:] / spd[:, 1:]
        for c, name in enumerate(self.CLASSES):
            if self.count[c].sum() == 0:
                continue
            dyn = norm[c][np.isfinite(norm[c])]
            per_class[name] = {"static_EPE": float(epe[c, 0]),
                               "dynamic_normalized": float(dyn.mean()) if len(dyn)
                               else float("nan")}
        statics = [v["static_EPE"] for v in per_class.values() if np.isfinite(v["static_EPE"])]
        dyns = [v["dynamic_normalized"] for v in per_class.values()
                if np.isfinite(v["dynamic_normalized"])]
        out["bucketed_static_EPE"] = float(np.mean(statics)) if statics else float("nan")
        out["bucketed_dynamic_normalized"] = float(np.mean(dyns)) if dyns else float("nan")
        out["bucketed_per_class"] = per_class
        return out
