"""Bird's-eye-view pictures: point clouds, flow arrows and tracked boxes, as PNG and GIF.

Everything here takes LiDAR-frame arrays (x forward, y left); the picture
puts x up and y to the left, as a driver sees the road ahead.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from flowmot.boxes import bev_corners  # noqa: E402
from flowmot.io import atomic_open  # noqa: E402

_PALETTE = plt.get_cmap("tab20").colors


def track_colour(track_id: int) -> tuple[float, float, float]:
    """A stable colour per track id (the same id gets the same colour in every frame)."""
    return _PALETTE[(int(track_id) * 7) % len(_PALETTE)]


def _to_plot(xy_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LiDAR (x forward, y left) -> plot (horizontal = -y, vertical = x)."""
    return -xy_lidar[..., 1], xy_lidar[..., 0]


def draw_points(
    ax: Axes,
    points_lidar: np.ndarray,
    instance: np.ndarray | None = None,
    size: float = 1.5,
) -> None:
    """Scatter points, grey for background (-1), coloured by instance id otherwise."""
    if len(points_lidar) == 0:
        return
    h, v = _to_plot(points_lidar[:, :2])
    colours = np.full((len(points_lidar), 3), 0.6)
    if instance is not None:
        for inst in np.unique(instance[instance >= 0]):
            colours[instance == inst] = track_colour(inst)
    ax.scatter(h, v, s=size, c=colours, linewidths=0, rasterized=True)


def draw_flow(
    ax: Axes,
    points_lidar: np.ndarray,
    flow: np.ndarray,
    mask: np.ndarray | None = None,
    max_arrows: int = 400,
    seed: int = 0,
) -> None:
    """Draw flow arrows (p -> p + flow) for up to ``max_arrows`` points of ``mask``."""
    index = np.arange(len(points_lidar)) if mask is None else np.flatnonzero(mask)
    if len(index) == 0:
        return
    if len(index) > max_arrows:
        index = np.random.default_rng(seed).choice(index, max_arrows, replace=False)
    h, v = _to_plot(points_lidar[index, :2])
    dh, dv = _to_plot(flow[index, :2])
    ax.quiver(
        h,
        v,
        dh,
        dv,
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.002,
        color="crimson",
        alpha=0.8,
    )


def draw_boxes(
    ax: Axes,
    boxes_lidar: np.ndarray,
    track_ids: Sequence[int] | None = None,
    colour: str | None = None,
    linestyle: str = "-",
    label_ids: bool = True,
) -> None:
    """Outline boxes (a tick marks the front); coloured and labelled by track id if given."""
    if len(boxes_lidar) == 0:
        return
    corners = bev_corners(boxes_lidar)
    for index, quad in enumerate(corners):
        track_id = None if track_ids is None else int(track_ids[index])
        edge = colour or (track_colour(track_id) if track_id is not None else "k")
        closed = np.vstack([quad, quad[:1]])
        h, v = _to_plot(closed)
        ax.plot(h, v, color=edge, linestyle=linestyle, linewidth=1.2)
        front = quad[[0, 3]].mean(axis=0)
        centre = quad.mean(axis=0)
        fh, fv = _to_plot(np.vstack([centre, front]))
        ax.plot(fh, fv, color=edge, linewidth=1.0)
        if label_ids and track_id is not None:
            ax.text(*_to_plot(quad[0]), str(track_id), color=edge, fontsize=7)


def setup_bev_axes(ax: Axes, x_range=(-10.0, 70.0), y_range=(-30.0, 30.0), title: str = ""):
    """Equal-aspect BEV axes with metric labels."""
    ax.set_xlim(-y_range[1], -y_range[0])
    ax.set_ylim(*x_range)
    ax.set_aspect("equal")
    ax.set_xlabel("-y (m, right)")
    ax.set_ylabel("x (m, forward)")
    if title:
        ax.set_title(title, fontsize=9)


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save a figure to PNG atomically (temporary name, then rename) and close it."""
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def write_gif(png_paths: Sequence[str | Path], out_path: str | Path, fps: float = 5.0) -> Path:
    """Assemble PNG frames into an animated GIF (written atomically)."""
    from PIL import Image

    out_path = Path(out_path)
    frames = [Image.open(p).convert("RGB") for p in png_paths]
    if not frames:
        raise ValueError("write_gif: no frames")
    size = frames[0].size
    frames = [f if f.size == size else f.resize(size) for f in frames]
    with atomic_open(out_path, "wb") as handle:
        frames[0].save(
            handle,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=int(1000 / fps),
            loop=0,
        )
    return out_path
