"""A box-based oracle scene-flow estimator: flow from ground-truth boxes + ego motion.

For any frame pair (t, t+k) with ground-truth boxes and track ids in both
frames and the ego motion between them, each point of frame t inside a box
whose track id exists in both frames moves rigidly with that box; every other
point is taken as static and moves by the inverse ego motion. The flow follows
docs/architecture.md's convention (``p + f`` in frame t+k's LiDAR frame). It is exact for
rigid objects whose box is labelled in both frames, so it works for 10 Hz and
5 Hz pairs alike, on our simulated roots and on real KITTI labels (where
objects outside the labelled camera field of view are treated as static).
"""

from __future__ import annotations

import numpy as np

from flowmot.boxes import as_boxes, points_in_boxes


def _box_poses(boxes_lidar: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` frame-from-box transforms (rotation about z by yaw, then the centre)."""
    cos, sin = np.cos(boxes_lidar[:, 6]), np.sin(boxes_lidar[:, 6])
    poses = np.tile(np.eye(4), (len(boxes_lidar), 1, 1))
    poses[:, 0, 0], poses[:, 0, 1] = cos, -sin
    poses[:, 1, 0], poses[:, 1, 1] = sin, cos
    poses[:, :3, 3] = boxes_lidar[:, :3]
    return poses


def ego_motion(world_from_lidar_t: np.ndarray, world_from_lidar_t1: np.ndarray) -> np.ndarray:
    """``(4, 4)`` transform taking frame t's LiDAR coordinates into frame t1's."""
    return np.linalg.inv(np.asarray(world_from_lidar_t1, float)) @ np.asarray(
        world_from_lidar_t, float
    )


class BoxOracleFlow:
    """Oracle estimator for one frame pair.

    Args:
        boxes_t_lidar: ``(A, 7)`` ground-truth boxes of frame t, LiDAR frame t.
        ids_t: ``(A,)`` their track ids.
        boxes_t1_lidar: ``(B, 7)`` ground-truth boxes of frame t1, LiDAR frame t1.
        ids_t1: ``(B,)`` their track ids.
        t1_from_t: ``(4, 4)`` ego motion, frame t LiDAR -> frame t1 LiDAR
            (see :func:`ego_motion`); identity for a static sensor.
        margin: metres added to l, w and h (the bottom face stays) when
            deciding which points a box holds, since LiDAR returns lie on (and
            noise puts them just outside) the tight box surface.
    """

    cache_key = "oracle-boxes-v1"
    cacheable = False  # built per pair from labels: cheap, and never worth storing

    def __init__(
        self,
        boxes_t_lidar: np.ndarray,
        ids_t: np.ndarray,
        boxes_t1_lidar: np.ndarray,
        ids_t1: np.ndarray,
        t1_from_t: np.ndarray | None = None,
        margin: float = 0.1,
    ) -> None:
        boxes_t = as_boxes(boxes_t_lidar, "boxes_t_lidar")
        boxes_t1 = as_boxes(boxes_t1_lidar, "boxes_t1_lidar")
        ids_t = np.asarray(ids_t).reshape(-1)
        ids_t1 = np.asarray(ids_t1).reshape(-1)
        self.t1_from_t = np.eye(4) if t1_from_t is None else np.asarray(t1_from_t, float)
        where_t1 = {int(i): k for k, i in enumerate(ids_t1)}
        both = [k for k, i in enumerate(ids_t) if int(i) in where_t1]
        self._boxes_t = boxes_t[both]
        grown = self._boxes_t.copy()  # grown sideways and upwards, never below the bottom face
        grown[:, 3:6] += margin
        grown[:, 2] += margin / 2
        self._grown_t = grown
        pose_t = _box_poses(self._boxes_t)
        pose_t1 = _box_poses(boxes_t1[[where_t1[int(ids_t[k])] for k in both]])
        # moves a point of frame t with its box into frame t1: T1 @ inv(T0)
        self._motions = pose_t1 @ np.linalg.inv(pose_t) if both else np.zeros((0, 4, 4))

    def estimate(self, pc1: np.ndarray, pc2: np.ndarray) -> np.ndarray:
        """Flow ``(N1, 3)`` of ``pc1`` (frame t points) into frame t1; ``pc2`` is unused."""
        del pc2
        points = np.asarray(pc1, dtype=np.float64)[:, :3]
        moved = points @ self.t1_from_t[:3, :3].T + self.t1_from_t[:3, 3]
        if len(self._boxes_t) and len(points):
            owner = points_in_boxes(points, self._grown_t)
            inside = owner >= 0
            motion = self._motions[owner[inside]]
            moved[inside] = np.einsum("nij,nj->ni", motion[:, :3, :3], points[inside]) \
                + motion[:, :3, 3]
        return (moved - points).astype(np.float32)


class BoxOracle:
    """The box oracle as a registered flow estimator (``ESTIMATORS["oracle"]``).

    Not a per-cloud estimator: it builds one :class:`BoxOracleFlow` per frame pair from
    the two frames' ground-truth boxes, track ids and world-from-LiDAR poses (any
    objects with ``gt_boxes``, ``gt_ids`` and ``pose_world_lidar``, such as
    ``flowmot.online.Frame``). Not to be confused with ``ESTIMATORS["truth"]``, which
    replays the simulator's exact per-point flow and exists only for simulated pairs.
    """

    cache_key = BoxOracleFlow.cache_key
    cacheable = False

    def __init__(self, margin: float = 0.1) -> None:
        self.margin = margin

    def for_pair(self, prev, frame) -> BoxOracleFlow:
        """The oracle of the pair (prev -> frame); no ego motion if a pose is missing."""
        motion = None
        if prev.pose_world_lidar is not None and frame.pose_world_lidar is not None:
            motion = ego_motion(prev.pose_world_lidar, frame.pose_world_lidar)
        return BoxOracleFlow(prev.gt_boxes, prev.gt_ids, frame.gt_boxes, frame.gt_ids, motion,
                             margin=self.margin)

    def estimate(self, pc1, pc2):
        from flowmot.errors import FlowMOTError

        raise FlowMOTError("the box oracle is built per frame pair from labels: use "
                           "BoxOracle.for_pair(prev, frame) or flowmot.online.flow_source")
