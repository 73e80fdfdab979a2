"""Reports: the paper-style table (percentages), a summary text, JSON, and the recall curves."""

from __future__ import annotations

from pathlib import Path

from flowmot.evaluate.metrics import STATUS_OK, CategoryResult
from flowmot.io import atomic_open, atomic_write_json, atomic_write_text

_COLUMNS = (
    ("sAMOTA", "sAMOTA", True), ("AMOTA", "AMOTA", True), ("AMOTP", "AMOTP", True),
    ("MOTA", "MOTA", True), ("MOTP", "MOTP", True), ("IDS", "IDS", False),
    ("FRAG", "FRAG", False), ("FP", "FP", False), ("FN", "FN", False),
    ("HOTA", "HOTA", True),
)


def _header(results: list[CategoryResult]) -> str:
    r = results[0]
    kind = "3D IoU" if r.metric == "3d" else "2D IoU"
    return f"{kind} >= {r.iou_threshold:g}, {r.frames} frames, protocol {r.protocol.name}"


def format_table(results: list[CategoryResult]) -> str:
    """A table like the paper's: rates in percent, counts as integers, one row per category."""
    if not results:
        return "(nothing evaluated)\n"
    lines = [_header(results)]
    head = f"{'Category':<11}" + "".join(f"{name:>8}" for name, _, _ in _COLUMNS)
    lines += [head, "-" * len(head)]
    for r in results:
        if r.status != STATUS_OK:
            lines.append(f"{r.category:<11}  ({r.status}; {r.n_gt} ground-truth boxes)")
            continue
        d = r.to_dict()
        cells = []
        for _, key, rate in _COLUMNS:
            value = d.get(key)
            if value is None:
                cells.append(f"{'-':>8}")
            else:
                cells.append(f"{100 * value:8.2f}" if rate else f"{int(value):8d}")
        lines.append(f"{r.category:<11}" + "".join(cells))
    ok = [r.to_dict() for r in results if r.status == STATUS_OK]
    if len(ok) > 1:  # AB3DMOT's "Overall": mean of the rates, sum of the counts
        cells = []
        for _, key, rate in _COLUMNS:
            values = [d[key] for d in ok if d.get(key) is not None]
            if len(values) != len(ok):
                cells.append(f"{'-':>8}")
            elif rate:
                cells.append(f"{100 * sum(values) / len(values):8.2f}")
            else:
                cells.append(f"{int(sum(values)):8d}")
        lines.append(f"{'Overall':<11}" + "".join(cells))
    return "\n".join(lines) + "\n"


def format_summary(results: list[CategoryResult], notes: list[str] = ()) -> str:
    """Every number of every category, one per line, as plain text."""
    lines = []
    for r in results:
        lines.append(f"== {r.category} ({_header([r])}) ==")
        for key, value in r.to_dict().items():
            if key == "curve":
                continue
            if isinstance(value, dict):
                value = ", ".join(f"{k}={v}" for k, v in value.items())
            if isinstance(value, float):
                lines.append(f"{key:<16}{value:.6f}")
            else:
                lines.append(f"{key:<16}{value}")
        lines.append("")
    if notes:
        lines.append("notes:")
        lines += [f"  {n}" for n in notes]
    return "\n".join(lines) + "\n"


def results_dict(results: list[CategoryResult]) -> dict:
    """The ``--json`` content: one entry per category (docs/architecture.md)."""
    return {r.category: r.to_dict() for r in results}


def write_json(path: str | Path, results: list[CategoryResult]) -> None:
    """Write the JSON file atomically, as strict JSON (an undefined metric is ``null``)."""
    atomic_write_json(path, results_dict(results))


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    atomic_write_text(path, text)


def plot_curves(path: str | Path, results: list[CategoryResult]) -> bool:
    """PNG of MOTA and sMOTA against recall, one panel per evaluated category.

    Returns:
        False when no category could be plotted (nothing is written).
    """
    ok = [r for r in results if r.status == STATUS_OK and r.sweep.recalls]
    if not ok:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ok), figsize=(4.2 * len(ok), 3.6), squeeze=False)
    for ax, r in zip(axes[0], ok, strict=True):
        c = r.sweep.curve
        x = c["target_recall"]
        ax.plot(x, c["sMOTA"], "o-", ms=3, label=f"sMOTA (sAMOTA {r.sweep.sAMOTA:.1%})")
        ax.plot(x, c["MOTA"], "s-", ms=3, label=f"MOTA (AMOTA {r.sweep.AMOTA:.1%})")
        ax.set_xlim(0, 1.02)
        ax.set_ylim(min(0.0, min(c["MOTA"]) - 0.05), 1.05)
        ax.set_xlabel("recall (target of the sweep)")
        ax.set_title(f"{r.category}, {_header([r])}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0][0].set_ylabel("MOTA / sMOTA")
    fig.tight_layout()
    try:
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, dpi=110, format="png")
    finally:
        plt.close(fig)
    return True
