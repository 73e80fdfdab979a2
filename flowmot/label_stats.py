"""Statistics of a root's labels that tell simulated traffic from KITTI's (``flowmot label-stats``).

Every statistic is defined once, in docs/label_stats.md; the functions here compute them
from :class:`SequenceLabels` (label rows in KITTI's rectified camera frame, optional ego
poses and speeds) and never read files, except :func:`read_root`, the one I/O edge, which
finds a root's ``label_02`` files (and ``oxts`` with ``calib`` where they exist) and reads
them with the project's KITTI readers.

Only the labels are used, never scans, so a simulated root and KITTI's tracking ground
truth (which ships without scans) are measured the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowmot import kitti
from flowmot.errors import KittiFormatError
from flowmot.kitti._text import data_line_numbers
from flowmot.kitti.tracking import LABEL_COLUMNS, RESULT_COLUMNS

CATEGORIES = ("Car", "Pedestrian", "Cyclist")  # default classes (KITTI's three evaluated ones)
RANGE_EDGES = np.arange(0.0, 102.0, 2.0)  # [m] ground distance from the camera
STEP_EDGES = np.arange(0.0, 3.05, 0.05)  # [m] relative step between consecutive frames
TRACK_EDGES = np.arange(1.0, 506.0, 5.0)  # [frames] track length
EGO_SPEED_EDGES = np.arange(0.0, 30.5, 0.5)  # [m/s]
STATIC_STEP = 0.05  # [m] a row moving less than this in the world since its last frame is static
STOPPED_SPEED = 0.5  # [m/s] the ego counts as stopped below this


@dataclass(frozen=True)
class SequenceLabels:
    """One sequence's labels, DontCare rows removed.

    Attributes:
        rows: object rows, camera frame (``TrackingRows.location`` is the bottom centre).
        frames: labelled frames: frames holding at least one object row of any class.
        centres_world: ``(N, 3)`` row centres in a world frame, when poses exist, else None.
        ego_speed: ``(F,)`` ego speed of each frame [m/s] when poses exist, else None.
    """

    rows: kitti.TrackingRows
    frames: int
    centres_world: np.ndarray | None = None
    ego_speed: np.ndarray | None = None


def _percentiles(values: np.ndarray, edges: np.ndarray) -> dict[str, Any]:
    values = np.asarray(values, dtype=np.float64)
    hist = np.histogram(np.clip(values, edges[0], edges[-1] - 1e-9), bins=edges)[0]
    if not len(values):
        return {"median": None, "p10": None, "p90": None, "count": 0, "hist": hist.tolist()}
    p10, median, p90 = np.percentile(values, [10, 50, 90])
    return {"median": float(median), "p10": float(p10), "p90": float(p90),
            "count": int(len(values)), "hist": hist.tolist()}


def track_steps(frame: np.ndarray, track_id: np.ndarray, xyz: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of each row since its track's previous frame.

    Returns:
        ``(index, step)``: the rows whose track was labelled in the frame just before
        (frame - 1), and the length of their centre's move [m].
    """
    order = np.lexsort((frame, track_id))
    f, t, p = frame[order], track_id[order], xyz[order]
    follows = (t[1:] == t[:-1]) & (f[1:] == f[:-1] + 1)
    step = np.linalg.norm(p[1:] - p[:-1], axis=1)
    return order[1:][follows], step[follows]


def track_lengths(track_id: np.ndarray) -> np.ndarray:
    """Rows per track (a track's labelled frames)."""
    return np.unique(track_id, return_counts=True)[1]


def _shares(values: np.ndarray, levels: int) -> list[float | None]:
    if not len(values):
        return [None] * levels
    return [float(np.mean(values == k)) for k in range(levels)]


def category_statistics(sequences: Sequence[SequenceLabels], category: str) -> dict[str, Any]:
    """The statistics of one class over sequences (docs/label_stats.md defines each)."""
    frames = sum(s.frames for s in sequences)
    ranges, steps, occluded, truncated, lengths, static = [], [], [], [], [], []
    has_world = all(s.centres_world is not None for s in sequences) and bool(sequences)
    for s in sequences:
        pick = np.array([t == category for t in s.rows.type], dtype=bool)
        rows = s.rows.select(pick)
        ranges.append(np.hypot(rows.location[:, 0], rows.location[:, 2]))
        steps.append(track_steps(rows.frame, rows.track_id, rows.location)[1])
        occluded.append(rows.occluded)
        truncated.append(rows.truncated)
        lengths.append(track_lengths(rows.track_id))
        if has_world:
            world = s.centres_world[pick]
            static.append(track_steps(rows.frame, rows.track_id, world)[1] < STATIC_STEP)
    objects = int(sum(len(r) for r in ranges))
    occluded_all, truncated_all = np.concatenate(occluded), np.concatenate(truncated)
    static_all = np.concatenate(static) if has_world else np.zeros(0, dtype=bool)
    return {
        "objects": objects,
        "tracks": int(sum(len(n) for n in lengths)),
        "objects_per_frame": objects / frames if frames else None,
        "range": _percentiles(np.concatenate(ranges), RANGE_EDGES),
        "relative_step": _percentiles(np.concatenate(steps), STEP_EDGES),
        "occluded_shares": _shares(occluded_all, 4),
        "truncated_shares": _shares(truncated_all, 3),
        "track_length": _percentiles(np.concatenate(lengths), TRACK_EDGES),
        "static_share": float(np.mean(static_all)) if len(static_all) else None,
    }


def ego_statistics(sequences: Sequence[SequenceLabels]) -> dict[str, Any] | None:
    """Ego speed histogram and stopped share, or None when a sequence has no poses."""
    if not sequences or any(s.ego_speed is None for s in sequences):
        return None
    speed = np.concatenate([s.ego_speed for s in sequences])
    out = _percentiles(speed, EGO_SPEED_EDGES)
    out["stopped_share"] = float(np.mean(speed < STOPPED_SPEED)) if len(speed) else None
    return out


def summarise_sequences(sequences: Sequence[SequenceLabels],
                        categories: Sequence[str] = CATEGORIES) -> dict[str, Any]:
    """All statistics of one input: per class, and the ego's."""
    return {
        "sequences": len(sequences),
        "frames": int(sum(s.frames for s in sequences)),
        "categories": {c: category_statistics(sequences, c) for c in categories},
        "ego_speed": ego_statistics(sequences),
    }


# Rows of the printed table: (label, key path under a category, format); "{c}" = category.
TABLE_ROWS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("{c}: objects per frame", ("objects_per_frame",), "{:.2f}"),
    ("{c}: tracks", ("tracks",), "{:.0f}"),
    ("{c}: range median [m]", ("range", "median"), "{:.1f}"),
    ("{c}: range p10 [m]", ("range", "p10"), "{:.1f}"),
    ("{c}: range p90 [m]", ("range", "p90"), "{:.1f}"),
    ("{c}: relative step median [m]", ("relative_step", "median"), "{:.2f}"),
    ("{c}: relative step p90 [m]", ("relative_step", "p90"), "{:.2f}"),
    ("{c}: share occluded = 0", ("occluded_shares", 0), "{:.2f}"),
    ("{c}: share truncated = 0", ("truncated_shares", 0), "{:.2f}"),
    ("{c}: track length median [frames]", ("track_length", "median"), "{:.0f}"),
    ("{c}: share static in the world", ("static_share",), "{:.2f}"),
)


def _lookup(value: Any, keys: Sequence[Any]) -> Any:
    for k in keys:
        if isinstance(value, dict):
            value = value.get(k)
        elif isinstance(value, list) and isinstance(k, int) and k < len(value):
            value = value[k]
        else:
            return None
    return value


def format_table(summaries: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """A Markdown table, one column per input; ``-`` where a statistic is undefined."""
    lines = ["| statistic | " + " | ".join(names) + " |", "| --- |" + " ---: |" * len(names)]
    categories = list(dict.fromkeys(c for s in summaries for c in s["categories"]))
    rows = [(label.format(c=c), ("categories", c, *keys), fmt)
            for c in categories for label, keys, fmt in TABLE_ROWS]
    rows = [("frames", ("frames",), "{:.0f}"), *rows,
            ("ego speed median [m/s]", ("ego_speed", "median"), "{:.1f}"),
            ("ego share stopped", ("ego_speed", "stopped_share"), "{:.2f}")]
    for label, keys, fmt in rows:
        cells = [("-" if (v := _lookup(s, keys)) is None else fmt.format(v)) for s in summaries]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_comparison(summaries: Sequence[dict[str, Any]], names: Sequence[str],
                    path: str | Path) -> Path:
    """One PNG: per class (rows) the range, relative-step and track-length histograms
    (columns), inputs overlaid as shares, the first input in black; the ego speed last."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flowmot.viz import save_figure

    categories = list(dict.fromkeys(c for s in summaries for c in s["categories"]))
    panels = (("range", RANGE_EDGES, "range from the camera [m]"),
              ("relative_step", STEP_EDGES, "relative step [m]"),
              ("track_length", TRACK_EDGES, "track length [frames]"))
    fig, axes = plt.subplots(len(categories) + 1, 3, figsize=(14, 3.0 * (len(categories) + 1)),
                             squeeze=False)
    colours = ["black"] + [f"C{k}" for k in range(9)]
    for row, category in enumerate(categories):
        for col, (key, edges, xlabel) in enumerate(panels):
            ax = axes[row, col]
            for s, name, colour in zip(summaries, names, colours, strict=False):
                _draw_hist(ax, _lookup(s, ("categories", category, key, "hist")), edges,
                           name, colour)
            ax.set_title(f"{category}: {xlabel}", fontsize=9)
            ax.set_ylabel("share")
    ego = axes[-1, 0]
    for s, name, colour in zip(summaries, names, colours, strict=False):
        _draw_hist(ego, _lookup(s, ("ego_speed", "hist")), EGO_SPEED_EDGES, name, colour)
    ego.set_title("ego speed [m/s] (inputs with poses)", fontsize=9)
    for ax in axes[-1, 1:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _draw_hist(ax, hist: list[int] | None, edges: np.ndarray, name: str, colour: str) -> None:
    if hist is None or not sum(hist):
        return
    share = np.asarray(hist, dtype=np.float64) / sum(hist)
    ax.stairs(share, edges, label=name, color=colour, linewidth=1.4 if colour == "black" else 1.1)


# ---------------------------------------------------------------- the file edge


def label_files(path: str | Path) -> list[Path]:
    """The label files of an input: ``[training/]label_02/*.txt`` of a root, or the
    ``*.txt`` of a folder of label files.

    Raises:
        KittiFormatError: the folder does not exist or holds no label file.
    """
    root = Path(path)
    if not root.is_dir():
        raise KittiFormatError("not a folder", root)
    for folder in (root / "training" / "label_02", root / "label_02", root):
        files = sorted(folder.glob("*.txt"))
        if files:
            return files
    raise KittiFormatError("no label files (looked for training/label_02/*.txt, "
                           "label_02/*.txt, *.txt)", root)


def read_labels(path: Path) -> kitti.TrackingRows:
    """A checked ``label_02`` file without its DontCare rows.

    Raises:
        KittiFormatError: empty file; malformed line (the reader's checks, 17 columns, a
            known type, positive sizes, each track once a frame); message ``path:line``.
    """
    rows = kitti.read_tracking(path)
    lines = data_line_numbers(path, "label")
    if not len(rows):
        raise KittiFormatError("empty label file: no object rows", path, 1)
    if rows.score is not None:
        raise KittiFormatError(f"expected {LABEL_COLUMNS} columns (a label "
                               f"file), found {RESULT_COLUMNS} (a results file)",
                               path, lines[0])
    kitti.check_label_types(rows, path)
    real = ~rows.dontcare_mask()
    bad = np.flatnonzero(real & (rows.dims_hwl <= 0).any(axis=1))
    if len(bad):
        raise KittiFormatError("box size h, w, l must be positive", path, lines[bad[0]])
    real_index = np.flatnonzero(real)
    key = rows.frame[real_index] * (int(rows.track_id.max()) + 2) + rows.track_id[real_index]
    _, first = np.unique(key, return_index=True)
    if len(first) < len(real_index):
        repeated = np.setdiff1d(np.arange(len(real_index)), first)[0]
        raise KittiFormatError("track id appears twice in one frame", path,
                               lines[real_index[repeated]])
    return rows.select(real)


def read_sequence(label_file: Path) -> SequenceLabels:
    """A sequence's labels, with world centres and ego speeds when its root holds
    ``oxts/SSSS.txt`` and ``calib/SSSS.txt`` beside ``label_02``."""
    rows = read_labels(label_file)
    folder = label_file.parent.parent
    oxts_file = folder / "oxts" / label_file.name
    calib_file = folder / "calib" / label_file.name
    frames = len(np.unique(rows.frame))
    if label_file.parent.name != "label_02" or not (oxts_file.is_file() and calib_file.is_file()):
        return SequenceLabels(rows, frames)
    oxts = kitti.read_oxts(oxts_file)
    calib = kitti.read_calib(calib_file)
    if len(rows) and rows.frame.max() >= len(oxts):
        raise KittiFormatError(f"labels reach frame {rows.frame.max()} but the oxts file has "
                               f"{len(oxts)} frames", oxts_file)
    poses = kitti.oxts_to_lidar_poses(oxts, calib)
    centres_lidar = rows.boxes_lidar(calib)[:, :3]
    homogeneous = np.concatenate([centres_lidar, np.ones((len(rows), 1))], axis=1)
    world = np.einsum("nij,nj->ni", poses[rows.frame], homogeneous)[:, :3]
    speed = np.hypot(oxts[:, 8], oxts[:, 9])  # vf, vl: forward and leftward velocity
    return SequenceLabels(rows, frames, world, speed)


def read_root(path: str | Path, progress: bool = False) -> list[SequenceLabels]:
    """Every sequence of an input (see :func:`label_files`)."""
    from tqdm import tqdm

    files = label_files(path)
    return [read_sequence(f) for f in tqdm(files, desc=f"label-stats {Path(path).name}",
                                           disable=not progress)]


def summarise(path: str | Path, categories: Sequence[str] = CATEGORIES,
              progress: bool = False) -> dict[str, Any]:
    """Read an input (:func:`read_root`) and compute its statistics."""
    out = summarise_sequences(read_root(path, progress), categories)
    out["path"] = str(path)
    return out
