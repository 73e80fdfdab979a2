"""Scene-flow truth through the env: p + flow lands on the same surface one scan later."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401


def point_triangle_distance(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Distance of each point (P, 3) to the nearest of triangles (T, 3, 3), brute force.

    Closest point on a triangle by projecting onto its plane when the foot is
    inside, else onto the nearest edge segment.
    """
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    n = np.cross(b - a, c - a)
    n_len = np.linalg.norm(n, axis=1)
    good = n_len > 1e-12
    a, b, c, n = a[good], b[good], c[good], n[good] / n_len[good, None]
    d = points[:, None, :] - a[None]  # (P, T, 3)
    dist_plane = np.einsum("ptk,tk->pt", d, n)
    foot = points[:, None, :] - dist_plane[..., None] * n[None]

    def inside(p):
        c0 = np.einsum("ptk,tk->pt", np.cross(b - a, p - a), n) >= -1e-12
        c1 = np.einsum("ptk,tk->pt", np.cross(c - b, p - b), n) >= -1e-12
        c2 = np.einsum("ptk,tk->pt", np.cross(a - c, p - c), n) >= -1e-12
        return c0 & c1 & c2

    best = np.where(inside(foot), np.abs(dist_plane), np.inf)
    for s0, s1 in ((a, b), (b, c), (c, a)):
        seg = s1 - s0
        t = np.einsum("ptk,tk->pt", points[:, None, :] - s0[None], seg) / np.einsum(
            "tk,tk->t", seg, seg)
        t = np.clip(t, 0.0, 1.0)
        closest = s0[None] + t[..., None] * seg[None]
        best = np.minimum(best, np.linalg.norm(points[:, None, :] - closest, axis=-1))
    return best.min(axis=1)


def actor_surface_hits(prev_scan, flow: np.ndarray, scene, pose_next: np.ndarray,
                       tol: float = 0.01) -> list[tuple[str, int, int, np.ndarray]]:
    """Per actor of ``prev_scan`` still in ``scene`` (the next scan's): its category, its
    points, how many of them ``p + flow`` puts within ``tol`` of its surface (brute-force
    point-to-triangle distance, in the next scan's LiDAR frame), and their mean flow."""
    moved = prev_scan.points[:, :3].astype(np.float64) + flow
    lidar_from_world = np.linalg.inv(pose_next)
    hits = []
    for tid in np.unique(prev_scan.instance[prev_scan.instance >= 0]):
        actor = scene.get(int(tid))
        if actor is None:
            continue
        mask = prev_scan.instance == tid
        verts = actor.vertices_world() @ lidar_from_world[:3, :3].T + lidar_from_world[:3, 3]
        dist = point_triangle_distance(moved[mask], verts[actor.faces])
        hits.append((actor.category, int(mask.sum()), int((dist <= tol).sum()),
                     flow[mask].mean(axis=0)))
    return hits


def test_point_triangle_distance_reference():
    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    pts = np.array([[0.2, 0.2, 0.5], [2.0, 0.0, 0.0], [-1.0, -1.0, 0.0]])
    np.testing.assert_allclose(point_triangle_distance(pts, tri), [0.5, 1.0, np.sqrt(2)])


@pytest.mark.parametrize("env_id, steps", [("flowmot/HighwayLidar-v0", 3),
                                           ("flowmot/RoundaboutLidar-v0", 8)])
def test_flow_lands_on_the_same_surface(env_id, steps):
    env = gym.make(env_id, config={"lidar": "vlp16", "lidar_noise": False, "frame_rate": 5.0})
    env.reset(seed=4)
    u = env.unwrapped
    for _ in range(steps):
        env.step(1)
    prev_scan = u._frame.scan
    env.step(1)
    info = env.unwrapped.labels()
    flow, scene_next, pose_next = info["flow"], u._frame.scene, info["ego_pose"]
    assert flow.shape == (len(prev_scan.points), 3) and flow.dtype == np.float32
    hits = actor_surface_hits(prev_scan, flow, scene_next, pose_next)
    checked = sum(n for _, n, _, _ in hits)
    close = sum(c for _, _, c, _ in hits)
    speeds = [np.linalg.norm(mean) for _, _, _, mean in hits]
    assert checked > 200
    assert close / checked >= 0.99
    assert max(speeds) > 0.5  # something really moved in the LiDAR frame
    # static world points move by the inverse ego motion only
    moved = prev_scan.points[:, :3].astype(np.float64) + flow
    lidar_from_world = np.linalg.inv(pose_next)
    static = (prev_scan.instance == -1)
    rigid = lidar_from_world @ u._prev.pose
    expected = prev_scan.points[static, :3] @ rigid[:3, :3].T + rigid[:3, 3]
    np.testing.assert_allclose(moved[static], expected, atol=1e-4)


def test_flow_absent_after_reset_and_valid_mask():
    env = gym.make("flowmot/IntersectionLidar-v0", config={"lidar": "vlp16"})
    env.reset(seed=0)
    info = env.unwrapped.labels()
    assert "flow" not in info
    env.step(1)
    info = env.unwrapped.labels()
    assert info["flow_valid"].dtype == bool and info["flow_valid"].shape == info["flow"].shape[:1]
