import numpy as np
import pytest

from lidar_sim import SHAPES, Actor, LidarSimError, Scene, barrier_segments
from lidar_sim.shapes import shape_template


@pytest.mark.parametrize(
    "box",
    [
        [0, 0, 0, 4, 2, np.nan, 0],
        [0, 0, 0, 4, 2, 1.5, np.inf],
        [0, 0, 0, 0, 2, 1.5, 0],
        [0, 0, 0, 4, -2, 1.5, 0],
        [0, 0, 0, 4, 2],
        "abc",
    ],
)
def test_bad_actor_box_names_actor(box):
    with pytest.raises(LidarSimError, match="actor 17"):
        Actor(17, "Car", box)


def test_bad_shape_and_ids():
    with pytest.raises(LidarSimError, match="sphere"):
        Actor(1, "Car", [0, 0, 0, 4, 2, 1.5, 0], shape="sphere")
    a = Actor(1, "Car", [0, 0, 0, 4, 2, 1.5, 0])
    with pytest.raises(LidarSimError, match="duplicate"):
        Scene([a, Actor(1, "Car", [9, 0, 0, 4, 2, 1.5, 0])])
    with pytest.raises(LidarSimError, match=">= 0"):
        Scene([Actor(-1, "Car", [0, 0, 0, 4, 2, 1.5, 0])])
    with pytest.raises(LidarSimError):
        Scene([a], ground_z=np.nan)
    with pytest.raises(LidarSimError):
        Scene([[0, 0, 0, 4, 2, 1.5, 0]])


@pytest.mark.parametrize("shape", SHAPES)
def test_shapes_lie_inside_unit_box_and_fill_it(shape):
    v, f = shape_template(shape)
    assert np.all(np.abs(v) <= 0.5 + 1e-12)
    # the mesh reaches every face of the box, so the box is a tight label
    assert np.allclose(v.min(0), -0.5) and np.allclose(v.max(0), 0.5)
    assert f.min() >= 0 and f.max() < len(v)
    # closed surface: every edge is shared by an even number of triangles
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts % 2 == 0)


def test_actor_vertices_follow_box():
    a = Actor(3, "Car", [10, -5, 0.75, 4, 2, 1.5, np.pi / 2], shape="car")
    v = a.vertices_world()
    assert np.allclose(v.min(0), [9, -7, 0]) and np.allclose(v.max(0), [11, -3, 1.5])


def test_scene_lookup():
    s = Scene([Actor(5, "Car", [0, 0, 0.75, 4, 2, 1.5, 0])])
    assert s.get(5).actor_id == 5 and s.get(6) is None
    assert s.boxes_world.shape == (1, 7) and s.actor_ids.tolist() == [5]
    assert Scene().boxes_world.shape == (0, 7)


def test_barrier_segments_cover_polyline():
    line = np.array([[0.0, -2.0], [100.0, -2.0], [100.0, 30.0]])
    bars = barrier_segments(line, height=0.8, thickness=0.3, max_length=25.0)
    assert len(bars) == 4 + 2
    assert all(b.category == "Barrier" and b.box[3] <= 25.0 for b in bars)
    assert sum(b.box[3] for b in bars) == pytest.approx(132.0)
    assert np.allclose([b.box[2] for b in bars], 0.4)
    assert bars[-1].box[6] == pytest.approx(np.pi / 2)
    with pytest.raises(LidarSimError):
        barrier_segments([[0, 0]])
