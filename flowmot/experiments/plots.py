"""Sweep curves: a metric against frame rate or speed, a line per method and drop pattern."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowmot.viz import save_figure  # noqa: E402


def method_name(row: dict) -> str:
    """Legend label of a sweep row: ``FlowMOT (nn)`` or ``AB3DMOT``."""
    if row["tracker"] == "flowmot":
        return f"FlowMOT ({row['flow']})"
    return "AB3DMOT"


def aggregate(rows: Sequence[dict], x_key: str, metric: str, fixed: dict) -> dict:
    """``{method: (xs, means, stds, n_seeds)}`` over rows matching ``fixed``, by ``x_key``.

    ``n_seeds`` is the smallest number of seeds behind any point of the curve.
    """
    buckets: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if any(row[k] != v for k, v in fixed.items()) or row.get(metric) is None:
            continue
        buckets[method_name(row)][float(row[x_key])].append(float(row[metric]))
    curves = {}
    for method, by_x in buckets.items():
        xs = sorted(by_x)
        curves[method] = (
            np.array(xs),
            np.array([np.mean(by_x[x]) for x in xs]),
            np.array([np.std(by_x[x]) for x in xs]),
            min(len(by_x[x]) for x in xs),
        )
    return curves


#: Line style per frame-drop pattern (colour is the method).
DROP_STYLES = {"none": "-", "kitti0001": "--", "every7": ":"}


def plot_sweep(rows: Sequence[dict], out_dir: Path) -> list[Path]:
    """Write sAMOTA and IDS against frame rate (per speed) and against speed (per rate).

    Every cell is drawn: one colour per method, one line style per drop pattern. Error
    bars (std over seeds) only where a point has at least two seeds; the title says how
    many seeds each point averages.
    """
    if not rows:
        return []
    written = []
    speeds = sorted({float(r["speed_scale"]) for r in rows})
    rates = sorted({float(r["hz"]) for r in rows})
    drops = sorted({r["drop"] for r in rows}, key=lambda d: (d != "none", d))
    methods = sorted({method_name(r) for r in rows})
    colours = {m: f"C{i % 10}" for i, m in enumerate(methods)}
    seed_counts = sorted({len({r["seed"] for r in rows if _same_cell(r, q)}) for q in rows})
    envs = sorted({r["env"] for r in rows})
    for env in envs:
        for x_key, panels, panel_key, xlabel in (
            ("hz", speeds, "speed_scale", "frame rate (Hz)"),
            ("speed_scale", rates, "hz", "traffic speed scale"),
        ):
            if len({float(r[x_key]) for r in rows}) < 2:
                continue
            fig, axes = plt.subplots(
                2, len(panels), figsize=(4 * len(panels), 6.5), squeeze=False, sharex=True
            )
            for column, panel in enumerate(panels):
                for line, metric in enumerate(("sAMOTA", "IDS")):
                    ax = axes[line, column]
                    scale = 100.0 if metric == "sAMOTA" else 1.0
                    for drop in drops:
                        fixed = {"drop": drop, "env": env, panel_key: panel}
                        for method, (xs, mean, std, n) in sorted(
                            aggregate(rows, x_key, metric, fixed).items()
                        ):
                            label = method if len(drops) == 1 else f"{method}, drop {drop}"
                            ax.errorbar(xs, mean * scale, yerr=std * scale if n >= 2 else None,
                                        marker="o", capsize=3, label=label,
                                        color=colours[method],
                                        linestyle=DROP_STYLES.get(drop, "-."))
                    ax.set_ylabel("sAMOTA (%)" if metric == "sAMOTA" else "ID switches")
                    ax.grid(alpha=0.3)
                    if line == 0:
                        ax.set_title(
                            f"{env}, {panel_key.replace('_', ' ')} = {panel:g}", fontsize=9
                        )
                    if line == 1:
                        ax.set_xlabel(xlabel)
                if column == 0:
                    axes[0, 0].legend(fontsize=7)
            fig.suptitle(_seed_title(seed_counts), fontsize=9)
            written.append(save_figure(fig, out_dir / f"sweep_{env}_vs_{x_key}.png"))
    return written


def _same_cell(a: dict, b: dict) -> bool:
    """Same cell but for the seed."""
    return all(a[k] == b[k] for k in ("env", "speed_scale", "hz", "drop", "tracker", "flow"))


def _seed_title(seed_counts: list[int]) -> str:
    if seed_counts == [1]:
        return "1 seed per point (no error bars)"
    counts = " or ".join(map(str, seed_counts))
    return f"Mean over {counts} seeds per point; error bars: std over seeds (where >= 2)"
