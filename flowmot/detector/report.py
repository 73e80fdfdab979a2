"""``detector-stats`` output: the table, the comparison with the reference, the PNG."""

from __future__ import annotations

from pathlib import Path

from flowmot.detector.reference import REFERENCE

# statistic -> (tolerance, relative?) for Car; Pedestrian and Cyclist get twice these
# (docs/detector.md, "How close it comes")
TOLERANCES = {"recall_by_range": (0.05, False), "lag1": (0.10, False),
              "miss_mean": (0.25, True), "miss_share_ge3": (0.08, False),
              "fp_persistence": (0.10, False), "fp_per_frame": (0.25, True),
              "error_std_by_range": (0.25, True), "mean_iou": (0.03, False),
              "share": (0.05, False), "autocorrelation": (0.10, False),
              "mid_gaps": (0.25, True), "iou_quantile": (0.03, False),
              "chain_mean": (0.25, True)}


def _get(stats: dict, path: tuple) -> float | None:
    """The value at ``path``, None where a level is missing (a statistic not measured)."""
    value = stats
    for key in path:
        if isinstance(value, dict):
            value = value.get(key)
        elif isinstance(value, list) and isinstance(key, int) and key < len(value):
            value = value[key]
        else:
            return None
    return value


def targets(range_bins: list[str]) -> list[tuple[str, tuple, str]]:
    """(name, key path into the statistics, tolerance kind) of every targeted statistic."""
    rows = [(f"recall {label} m", ("recall_by_range", b), "recall_by_range")
            for b, label in enumerate(range_bins)]
    rows += [(f"lag-1 autocorrelation {key}", ("lag1", key), "lag1") for key in ("dx", "dy", "dl")]
    rows += [("miss runs: mean", ("miss_runs", "mean"), "miss_mean"),
             ("miss runs: share >= 3", ("miss_runs", "share_ge3"), "miss_share_ge3"),
             ("FP persistence", ("fp_persistence",), "fp_persistence"),
             ("FP/frame", ("fp_per_frame",), "fp_per_frame")]
    rows += [(f"{key} std {bin_name} m", ("error_std_by_range", bin_name, key),
              "error_std_by_range")
             for bin_name in ("0-20", "20-40", "40-80") for key in ("dx", "dy")]
    rows.append(("mean 3D IoU of TPs", ("mean_iou",), "mean_iou"))
    return rows + TRACKING_TARGETS


#: The statistics that bear on tracking (``stats.tracking_statistics``), with their kinds.
TRACKING_TARGETS = [
    *[(f"misses: {k} share", ("tracking", "misses", k), "share") for k in ("head", "mid", "tail")],
    ("mid gaps per 100 frames", ("tracking", "misses", "mid_gaps_per_100"), "mid_gaps"),
    ("TP IoU p10", ("tracking", "tp_iou", "p10"), "iou_quantile"),
    ("TP IoU median", ("tracking", "tp_iou", "median"), "iou_quantile"),
    ("TP share IoU >= 0.7", ("share_iou_ge_0.7",), "share"),
    ("score AUC (TP over FP)", ("tracking", "scores", "auc"), "share"),
    ("FP share above TP median", ("tracking", "scores", "fp_above_tp_median"), "share"),
    ("FP share within 2 m of objects", ("tracking", "fp", "near_objects"), "share"),
    ("FP chain length mean", ("tracking", "fp", "chain_mean"), "chain_mean"),
    ("FP chain share >= 3", ("tracking", "fp", "chain_share_ge3"), "share"),
    *[(f"lag-1 autocorrelation {k}", ("tracking", "memory", "lag1", k), "autocorrelation")
      for k in ("yaw", "dw", "dh")],
    *[(f"{k} autocorrelation lag {lag}", ("tracking", "memory", k, i), "autocorrelation")
      for k in ("radial", "lateral") for i, lag in enumerate((1, 2, 5, 10))],
    ("dw autocorrelation lag 10", ("tracking", "memory", "dw_lag10"), "autocorrelation"),
    *[(f"per-track variance share {k}", ("tracking", "memory", "per_track_share", k), "share")
      for k in ("radial", "lateral", "dl", "dw")],
]


def check_statistics(stats: object, range_bins: list[str], source: str) -> None:
    """Refuse a statistics mapping (``--compare``'s) lacking a targeted statistic or holding
    something other than a number or null there.

    Raises:
        InputError: naming the key and the file.
    """
    from flowmot.errors import InputError

    for _, path, _ in targets(range_bins):
        if path[0] == "tracking" and not (isinstance(stats, dict) and "tracking" in stats):
            continue  # statistics written before the tracking ones were measured
        value = stats
        for depth, key in enumerate(path):
            name = ".".join(str(k) for k in path[:depth + 1])
            if isinstance(key, int) and isinstance(value, list) and key < len(value):
                value = value[key]
            elif isinstance(key, str) and isinstance(value, dict) and key in value:
                value = value[key]
            else:
                raise InputError(f"key {name!r} is missing (a --json of detector-stats holds "
                                 "it)", source)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise InputError(f"key {name!r} must be a number or null, got {value!r:.40}", source)


def comparison_rows(stats: dict, category: str, ref: dict | None = None
                    ) -> list[tuple[str, float | None, float | None, str, bool | None]]:
    """(statistic, measured, reference, tolerance, within?) for every targeted statistic;
    ``ref`` defaults to PointRCNN's (:data:`REFERENCE`)."""
    ref = REFERENCE[category] if ref is None else ref
    factor = 1.0 if category == "Car" else 2.0
    rows = []
    for name, path, kind in targets(stats["range_bins"]):
        tol, relative = TOLERANCES[kind]
        tol *= factor
        measured, reference = _get(stats, path), _get(ref, path)
        ok = None
        if measured is not None and reference is not None:
            gap = abs(measured - reference)
            ok = gap <= tol * abs(reference) + 1e-12 if relative else gap <= tol + 1e-12
        rows.append((name, measured, reference, f"±{tol:.0%}" if relative else f"±{tol:.2f}",
                     ok))
    return rows


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def format_table(stats: dict, category: str, reference: bool = False,
                 compare: dict | None = None, compare_name: str = "PointRCNN") -> str:
    """A plain-text table of the statistics; with ``reference`` the targeted ones beside
    PointRCNN's (or ``compare``'s, another run's statistics) and the tolerances."""
    s = stats
    lines = [f"{category}: {s['labels']} labels, {s['tp']} TP, {s['fp']} FP, {s['frames']} frames",
             f"  recall {_fmt(s['recall'])}  precision {_fmt(s['precision'])}  "
             f"FP/frame {_fmt(s['fp_per_frame'])}  FP persistence {_fmt(s['fp_persistence'])}",
             "  recall by range " + " / ".join(
                 f"{b}: {_fmt(r)}" for b, r in zip(s["range_bins"], s["recall_by_range"],
                                                   strict=True)),
             "  recall by occlusion 0-3 " + " / ".join(_fmt(r) for r in s["recall_by_occlusion"])]
    runs = s["miss_runs"]
    lines.append(f"  miss runs: {runs['count']}, mean {_fmt(runs['mean'])}, median "
                 f"{_fmt(runs['median'])}, share >= 3 {_fmt(runs['share_ge3'])}, >= 10 "
                 f"{_fmt(runs['share_ge10'])}")
    e = s["error_std"]
    lines.append(f"  TP error std dx {_fmt(e['dx'])} dy {_fmt(e['dy'])} yaw {_fmt(e['yaw'])}; "
                 + "; ".join(f"{k} m: {_fmt(v['dx'])} / {_fmt(v['dy'])}"
                             for k, v in s["error_std_by_range"].items()))
    lines.append(f"  mean IoU {_fmt(s['mean_iou'])}, share >= 0.7 {_fmt(s['share_iou_ge_0.7'])}, "
                 f"yaw flips {_fmt(s['yaw_flips'])}")
    lag = s["lag1"]
    lines.append(f"  lag-1 autocorrelation dx / dy / dl {_fmt(lag['dx'])} / {_fmt(lag['dy'])} / "
                 f"{_fmt(lag['dl'])}")
    if s["score_tp"] and s["score_fp"]:
        lines.append(f"  scores TP {s['score_tp'][0]:.2f} ({s['score_tp'][1]:.2f}) / FP "
                     f"{s['score_fp'][0]:.2f} ({s['score_fp'][1]:.2f})")
    if reference or compare is not None:
        rows = comparison_rows(stats, category, compare)
        lines.append(f"  {'statistic':<32} {'measured':>9} {compare_name[:9]:>9} {'tol':>6}  ok")
        for name, measured, ref, tol, ok in rows:
            mark = "–" if ok is None else ("yes" if ok else "NO")
            lines.append(f"  {name:<32} {_fmt(measured):>9} {_fmt(ref):>9} {tol:>6}  {mark}")
        judged = [r for r in rows if r[4] is not None]
        lines.append(f"  within tolerance: {sum(r[4] for r in judged)} of {len(judged)}")
    return "\n".join(lines) + "\n"


def plot(path: str | Path, stats_by_category: dict[str, dict], title: str = "") -> Path:
    """PNG: recall vs range, the miss-run histogram and the error autocorrelation, with the
    reference where it exists."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from flowmot.viz import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for k, (category, s) in enumerate(stats_by_category.items()):
        colour = f"C{k}"
        x = np.arange(len(s["range_bins"]))
        recall = [np.nan if r is None else r for r in s["recall_by_range"]]
        axes[0].plot(x, recall, "o-", color=colour, label=f"{category}")
        ref = [np.nan if r is None else r for r in REFERENCE[category]["recall_by_range"]]
        axes[0].plot(x, ref, "x--", color=colour, alpha=0.6, label=f"{category} PointRCNN")
        hist = np.asarray(s["miss_runs"]["histogram"], dtype=float)
        if hist.sum():
            lengths = np.arange(1, len(hist) + 1)
            axes[1].step(lengths, hist / hist.sum(), where="mid", color=colour, label=category)
        for key, style in (("dx", "-"), ("dy", ":"), ("dl", "-.")):
            ac = [np.nan if v is None else v for v in s["autocorrelation"][key]]
            axes[2].plot(np.arange(1, len(ac) + 1), ac, style, color=colour,
                         label=f"{category} {key}")
            axes[2].plot([1], [REFERENCE[category]["lag1"][key]], "x", color=colour)
    axes[0].set_xticks(np.arange(len(s["range_bins"])), s["range_bins"], fontsize=8)
    axes[0].set(xlabel="range bin [m]", ylabel="recall", ylim=(0, 1.02),
                title="recall vs range (x: PointRCNN reference)")
    axes[1].set(xlabel="miss-run length [frames]", ylabel="share of runs", xlim=(0.5, 20.5),
                title="miss-run histogram")
    axes[2].set(xlabel="lag [frames]", ylabel="autocorrelation", ylim=(-0.2, 1.0),
                title="TP error autocorrelation (x: PointRCNN lag 1)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)
