"""BEV drawing: the right colours land in the picture; GIFs hold every frame."""

import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from flowmot.viz import draw_boxes, save_figure, setup_bev_axes, track_colour, write_gif


def test_box_drawn_in_its_track_colour_and_place(tmp_path):
    fig, ax = plt.subplots(figsize=(4, 4))
    setup_bev_axes(ax, x_range=(0, 20), y_range=(-10, 10))
    ax.set_axis_off()
    ax.set_position([0, 0, 1, 1])
    draw_boxes(ax, np.array([[15.0, 5.0, 0, 4, 2, 1.5, 0]]), track_ids=[3], label_ids=False)
    path = save_figure(fig, tmp_path / "box.png")
    image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    match = np.abs(image - np.array(track_colour(3)) * 255).max(axis=2) <= 12
    rows, cols = np.nonzero(match)
    assert len(rows) > 20
    # x = 15 m forward is near the top quarter; y = +5 m (left) is the left half.
    assert rows.mean() / image.shape[0] < 0.4
    assert cols.mean() / image.shape[1] < 0.5
    assert track_colour(3) != track_colour(4)


def test_gif_has_every_frame(tmp_path):
    paths = []
    for index in range(3):
        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot([0, index], [0, 1])
        paths.append(save_figure(fig, tmp_path / f"f{index}.png"))
    gif = write_gif(paths, tmp_path / "anim.gif")
    assert Image.open(gif).n_frames == 3
    assert not list(tmp_path.glob(".*tmp*"))
