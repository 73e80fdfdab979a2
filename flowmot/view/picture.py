"""A bird's-eye picture of one :class:`~flowmot.view.scene.ViewFrame` (PNG, no Rerun).

One panel per results folder, side by side as in the demo's pictures: the scan, the
ground truth dashed, the detections in yellow, the tracklets in their track colour
(:func:`flowmot.viz.track_colour`, the colour the recording gives them) and, on the first
panel, FlowMOT's flow arrows. ``flowmot view --png`` draws the range's last frame.
"""

from __future__ import annotations

from pathlib import Path

from flowmot.view.scene import ViewFrame


def draw_bev(frame: ViewFrame, path: Path, *, colour: str = "height",
             x_range=(-10.0, 70.0), y_range=(-30.0, 30.0), max_arrows: int = 400) -> Path:
    """Write the frame's bird's-eye view to ``path`` (atomically) and return it; the scan
    is coloured by ``colour`` (``ViewOptions.colour``) as in the recording."""
    import matplotlib.pyplot as plt

    from flowmot.view.colours import value_rgb
    from flowmot.viz import draw_boxes, draw_flow, save_figure, setup_bev_axes

    rgb = value_rgb(frame.point_values, colour) / 255.0
    xyz = frame.points_lidar

    panels = list(frame.tracks.items()) or [("scan", None)]
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6.5), squeeze=False)
    for column, (ax, (name, tracks)) in enumerate(zip(axes[0], panels, strict=True)):
        setup_bev_axes(ax, x_range=x_range, y_range=y_range,
                       title=f"{name} — frame {frame.index}")
        ax.scatter(-xyz[:, 1], xyz[:, 0], s=0.5, c=rgb, linewidths=0,  # x up, y to the left
                   rasterized=True)
        if frame.truth is not None:
            draw_boxes(ax, frame.truth.boxes_lidar, colour="k", linestyle="--",
                       label_ids=False)
        if frame.detections is not None:
            draw_boxes(ax, frame.detections.boxes_lidar, colour="gold", label_ids=False)
        if tracks is not None:
            draw_boxes(ax, tracks.boxes_lidar, track_ids=tracks.ids)
        if column == 0 and frame.flow_vectors is not None:
            draw_flow(ax, frame.flow_origins_lidar, frame.flow_vectors, max_arrows=max_arrows)
    first = axes[0][0]
    first.plot([], [], "k--", label="ground truth")
    first.plot([], [], color="gold", label="detections")
    if frame.flow_vectors is not None:
        first.plot([], [], color="crimson", label="scene flow into this frame")
    first.legend(loc="lower left", fontsize=8)
    return save_figure(fig, path, dpi=90)
