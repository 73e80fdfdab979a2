"""Draw docs/figures/kitti_projection.png: LiDAR-frame boxes of the default rig
projected into image_02 with their clipped 2D boxes (``flowmot.kitti.image_boxes``).

Run from the repository root: ``PYTHONPATH=. python docs/figures/make_kitti_projection.py``
(or with the project installed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowmot.boxes import box_corners  # noqa: E402
from flowmot.kitti import default_calib, image_boxes  # noqa: E402

EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
         (0, 4), (1, 5), (2, 6), (3, 7)]  # fmt: skip


def main() -> None:
    calib = default_calib()
    boxes_lidar = np.array([
        [12.0, 3.0, -0.98, 4.2, 1.8, 1.5, 0.4],     # car ahead-left, turned
        [25.0, -4.0, -0.9, 4.5, 1.9, 1.6, 0.0],     # car ahead-right
        [7.0, -2.5, -0.85, 0.8, 0.7, 1.75, 1.2],    # pedestrian
        [6.0, 4.5, -0.9, 4.4, 1.8, 1.5, 0.1],       # car cut by the image border
        [1.0, -2.2, -0.9, 4.4, 1.8, 1.5, 0.0],      # car alongside: straddles the camera plane
        [-8.0, 0.0, -0.9, 4.4, 1.8, 1.5, 0.0],      # car behind: not visible
    ])  # fmt: skip
    bbox, visible = image_boxes(boxes_lidar, calib)
    width, height = calib.image_size
    fig, ax = plt.subplots(figsize=(12.42, 3.75 + 0.6), dpi=100)
    ax.set_xlim(-200, width + 200)
    ax.set_ylim(height + 150, -150)
    ax.add_patch(plt.Rectangle((0, 0), width - 1, height - 1, fill=False, color="k", lw=1.5))
    # ground points 1.73 m below the LiDAR, for orientation
    gx, gy = np.meshgrid(np.linspace(2, 60, 40), np.linspace(-20, 20, 41))
    ground = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.73)], axis=1)
    uv = calib.project_to_image(ground)
    ax.scatter(uv[:, 0], uv[:, 1], s=1, c="0.7")
    for k, box in enumerate(boxes_lidar):
        corners = box_corners(box[None])[0]
        depth = calib.image_depth(corners)
        color = f"C{k}"
        if (depth > 0.1).all():  # draw the wireframe where it projects cleanly
            pc = calib.project_to_image(corners)
            for a, b in EDGES:
                ax.plot(pc[[a, b], 0], pc[[a, b], 1], color=color, lw=1)
        if visible[k]:
            x1, y1, x2, y2 = bbox[k]
            ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color=color,
                                       lw=2, ls="--"))  # fmt: skip
            ax.text(x1 + 3, y1 + 14, f"box {k}", color=color, fontsize=9)
    hidden = ", ".join(str(k) for k in np.flatnonzero(~visible))
    ax.set_title(
        "default_calib(): 3D boxes (solid, fully in front only) and clipped 2D boxes "
        f"(dashed); not visible: box {hidden}"
    )
    ax.set_aspect("equal")
    fig.tight_layout()
    out = Path(__file__).with_name("kitti_projection.png")
    fig.savefig(out)
    print(out)


if __name__ == "__main__":
    main()
