"""An actor drawn with a user's mesh file (trimesh) casts like the same built-in shape.

Reference: trimesh makes a box and writes it as .obj; loaded as a shape it is the unit
box triangulated differently from the built-in "box" (scipy's hull), so the same rays
must return on the same planes. A wedge written as glTF (y up) and as .obj (z up) must
give the same template.
"""

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from lidar_sim import Actor, LidarSimError, Scene, cast_scan, get_lidar_spec, load_shape  # noqa: E402
from lidar_sim.shapes import shape_template  # noqa: E402

SPEC = get_lidar_spec("hdl64e").noiseless()


def _scene(shape: str) -> Scene:
    boxes = [[9.0, 2.0, 0.75, 4.5, 1.9, 1.5, 0.3], [-6.0, -5.0, 1.5, 10.0, 2.5, 3.0, 2.0],
             [3.0, 12.0, 0.9, 0.6, 0.6, 1.8, -1.0]]
    return Scene([Actor(i + 1, "Car", b, shape) for i, b in enumerate(boxes)], ground_z=0.0)


def test_a_trimesh_box_saved_as_obj_casts_the_built_in_box(tmp_path):
    path = tmp_path / "crate.obj"
    trimesh.creation.box(extents=(2.0, 3.0, 5.0)).export(path)  # any size: stretched
    name = load_shape(path)
    assert name == "crate"
    pose = np.eye(4)
    pose[2, 3] = 1.73
    mine = cast_scan(_scene(name), SPEC, pose, 0)
    ref = cast_scan(_scene("box"), SPEC, pose, 0)
    assert (ref.instance > 0).sum() > 2000
    ray = lambda s: s.azimuth_index.astype(np.int64) * SPEC.n_beams + s.ring  # noqa: E731
    np.testing.assert_array_equal(ray(mine), ray(ref))
    np.testing.assert_array_equal(mine.instance, ref.instance)
    np.testing.assert_allclose(mine.range, ref.range, atol=2e-5)
    np.testing.assert_allclose(mine.points, ref.points, atol=2e-5)


def test_a_gltf_mesh_with_y_up_gives_the_z_up_template(tmp_path):
    wedge_z_up = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [0, 0, 3], [2, 0, 3], [0, 1, 3]],
                          float)
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [0, 3, 5], [0, 5, 2], [1, 2, 5],
             [1, 5, 4]]
    trimesh.Trimesh(wedge_z_up, faces, process=False).export(tmp_path / "wedge.obj")
    y_up = wedge_z_up[:, [1, 2, 0]]  # glTF: x left, y up, z forward
    trimesh.Trimesh(y_up, faces, process=False).export(tmp_path / "wedge.glb")
    v_obj, f_obj = shape_template(load_shape(tmp_path / "wedge.obj", "wedge-obj"))
    v_glb, f_glb = shape_template(load_shape(tmp_path / "wedge.glb", "wedge-glb", y_up=True))
    np.testing.assert_allclose(v_obj.min(axis=0), -0.5)
    np.testing.assert_allclose(v_obj.max(axis=0), 0.5)
    tris = lambda v, f: np.sort(np.round(v[f], 9).reshape(len(f), -1), axis=0)  # noqa: E731
    np.testing.assert_allclose(tris(v_glb, f_glb), tris(v_obj, f_obj), atol=1e-6)


def test_bad_mesh_files_raise_one_line_errors(tmp_path):
    with pytest.raises(LidarSimError, match="missing.obj"):
        load_shape(tmp_path / "missing.obj")
    flat = tmp_path / "flat.obj"
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).export(flat)
    with pytest.raises(LidarSimError, match="flat along an axis"):
        load_shape(flat)
    box = tmp_path / "car.obj"
    trimesh.creation.box().export(box)
    with pytest.raises(LidarSimError, match="built-in"):
        load_shape(box)
    load_shape(box, "my-box")
    load_shape(box, "my-box")  # the same mesh again: a no-op
    other = tmp_path / "other.obj"
    trimesh.creation.icosphere().export(other)
    with pytest.raises(LidarSimError, match="already loaded"):
        load_shape(other, "my-box")
    with pytest.raises(LidarSimError, match="unknown shape"):
        Actor(1, "Car", [0, 0, 0, 1, 1, 1, 0], "never-loaded")
