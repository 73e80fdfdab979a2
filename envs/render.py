"""Bird's-eye view of one scan: points coloured by instance, boxes, flow arrows."""

from __future__ import annotations

from typing import Any

import numpy as np

from flowmot.boxes import bev_corners

VIEW_HALF = 60.0  # [m] half extent of the view around the sensor


def _instance_colours(instance: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """RGB per point: dark grey ground, light grey structures, one hue per track id."""
    colours = np.empty((len(instance), 3))
    colours[:] = (0.75, 0.75, 0.75)
    colours[ground] = (0.3, 0.3, 0.3)
    objects = instance >= 0
    hue = (instance[objects] * 0.61803398875) % 1.0
    import matplotlib.colors as mcolors

    colours[objects] = mcolors.hsv_to_rgb(np.stack([hue, np.full_like(hue, 0.8),
                                                    np.ones_like(hue)], axis=1))
    return colours


def render_bev(scan: Any, info: dict[str, Any], prev_scan: Any = None,
               flow: np.ndarray | None = None, prev_pose: np.ndarray | None = None,
               max_range: float = VIEW_HALF, size_px: int = 720) -> np.ndarray:
    """RGB image ``(H, W, 3)`` uint8 of the scan from above, LiDAR frame (forward up).

    Flow arrows (cyan) run from a subsample of the previous scan's object
    points, moved into this scan's frame with the two ego poses, to where the
    flow says they are now (``p + flow``): they show each object's own motion
    over one frame and end on this scan's points of that object.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    half = min(VIEW_HALF, float(max_range))
    fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)  # no pyplot: no global state
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_facecolor("black")
    pts = scan.points
    # Image convention: forward (+x) up, left (+y) to the left.
    keep = (np.abs(pts[:, 0]) < half) & (np.abs(pts[:, 1]) < half)
    colours = _instance_colours(scan.instance[keep], scan.ground[keep])
    ax.scatter(-pts[keep, 1], pts[keep, 0], s=0.3, c=colours, linewidths=0)
    for box, tid in zip(info["boxes"], info["track_ids"], strict=True):
        corners = bev_corners(box[None])[0]
        ring = np.vstack([corners, corners[:1]])
        ax.plot(-ring[:, 1], ring[:, 0], color="white", linewidth=0.6)
        front = (corners[0] + corners[3]) / 2
        ax.plot([-box[1], -front[1]], [box[0], front[0]], color="white", linewidth=0.6)
        if abs(box[0]) < half and abs(box[1]) < half:
            ax.text(-box[1], box[0], str(int(tid)), color="yellow", fontsize=5)
    if prev_scan is not None and flow is not None and prev_pose is not None and len(flow):
        moving = np.flatnonzero(prev_scan.instance >= 0)
        if len(moving):
            pick = moving[:: max(1, len(moving) // 300)]
            p_prev = prev_scan.points[pick, :3].astype(np.float64)
            now_from_prev = np.linalg.inv(info["ego_pose"]) @ prev_pose
            start = p_prev @ now_from_prev[:3, :3].T + now_from_prev[:3, 3]
            end = p_prev + flow[pick]
            ax.quiver(-start[:, 1], start[:, 0], -(end[:, 1] - start[:, 1]),
                      end[:, 0] - start[:, 0], angles="xy", scale_units="xy", scale=1.0,
                      color="cyan", width=0.0015)
    ax.plot([0], [0], marker="^", color="red", markersize=6)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
