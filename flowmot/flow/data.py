"""Scene-flow pair files: reading, FlowMOT's input preprocessing, moving-point labels, Dataset.

Pair files are ``<root>/scene_flow/SSSS/FFFFFF.npz`` (docs/architecture.md) with ``pos1``, ``pos2``,
``flow`` and optional ``instance1/2``, ``ground1/2``. The network input follows FlowMOT
(paper Sec. III-A): points in the camera's field of view expanded by a margin, ground points
excluded from the input (they stay in the files). Sampling N points per frame is random and
independent per frame (so there is no exact correspondence), with replacement only when a
frame has fewer than N points.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flowmot.boxes import rotation_z
from flowmot.errors import InputError
from flowmot.kitti.layout import split_path
from flowmot.kitti.splits import split_sequences as kitti_split_sequences
from flowmot.kitti.velodyne import check_coordinates
from flowmot.preprocess import (
    DEFAULT_FOV_MARGIN_DEG,
    FLOW_SAMPLE_POINTS,
    KITTI_HALF_FOV_DEG,
    expanded_fov_mask,
    ground_mask_ransac,
)

REQUIRED_KEYS = ("pos1", "pos2", "flow")
MOVING_THRESHOLD = 0.1  # [m] per frame pair; a point moves if its flow departs from ego flow


@dataclass
class FlowPair:
    """One pair file's arrays (LiDAR frames of t and t+1)."""

    pos1: np.ndarray
    pos2: np.ndarray
    flow: np.ndarray
    instance1: np.ndarray | None = None
    ground1: np.ndarray | None = None
    ground2: np.ndarray | None = None
    path: str | None = None


def load_pair(path: str | Path) -> FlowPair:
    """Read and validate one pair file; bad files raise ``InputError`` naming file and key."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise InputError(f"not a readable .npz file ({e})", path) from None
    for key in REQUIRED_KEYS:
        if key not in arrays:
            raise InputError(f"missing key '{key}'", path)

    def xyz(key: str) -> np.ndarray:
        a = arrays[key]
        if a.ndim != 2 or a.shape[1] != 3:
            raise InputError(f"key '{key}' has shape {a.shape}, expected (N, 3)", path)
        a = a.astype(np.float32, copy=False)
        check_coordinates(a, path, f"key '{key}': row")  # NaN/inf/3e38 break SVD and KD-trees
        return a

    pos1, pos2, flow = xyz("pos1"), xyz("pos2"), xyz("flow")
    if flow.shape != pos1.shape:
        raise InputError(f"key 'flow' has shape {flow.shape}, expected {pos1.shape}", path)

    def optional(key: str, n: int, dtype) -> np.ndarray | None:
        if key not in arrays:
            return None
        a = arrays[key].reshape(-1)
        if a.shape[0] != n:
            raise InputError(f"key '{key}' has {a.shape[0]} entries, expected {n}", path)
        return a.astype(dtype, copy=False)

    return FlowPair(
        pos1,
        pos2,
        flow,
        optional("instance1", len(pos1), np.int32),
        optional("ground1", len(pos1), bool),
        optional("ground2", len(pos2), bool),
        str(path),
    )


def split_sequences(root: str | Path, split: str) -> list[str]:
    """Sequence ids of a split, as :func:`flowmot.kitti.split_sequences` gives them
    (``splits/<split>.txt``, else KITTI's standard split), except that ``all`` without a
    split file means every sequence folder under ``scene_flow/``."""
    root = Path(root)
    if split == "all" and not split_path(root, "all").is_file():
        return sorted(p.name for p in (root / "scene_flow").glob("*") if p.is_dir())
    return kitti_split_sequences(root, split)


def pair_files(root: str | Path, split: str) -> list[Path]:
    """All pair files of a split, sorted by sequence then frame."""
    root = Path(root)
    if not (root / "scene_flow").is_dir():
        raise InputError("no scene_flow/ folder (run `flowmot simulate` first)", root)
    files = []
    for seq in split_sequences(root, split):
        files += sorted((root / "scene_flow" / seq).glob("[0-9]*.npz"))
    if not files:
        raise InputError(f"no scene-flow pairs in split '{split}'", root / "scene_flow")
    return files


def moving_mask(
    pos1: np.ndarray, flow: np.ndarray, static_ref: np.ndarray, threshold: float = MOVING_THRESHOLD
) -> np.ndarray | None:
    """Points whose flow departs by more than ``threshold`` from the ego-motion flow.

    The ego motion is the rigid transform (Kabsch fit) that maps the ``static_ref`` points
    (ground, which never moves) onto ``pos1 + flow``; None if fewer than 3 references.
    """
    if static_ref.sum() < 3:
        return None
    a = pos1[static_ref].astype(np.float64)
    b = a + flow[static_ref]
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    ego_flow = pos1 @ rot.T + (cb - rot @ ca) - pos1
    return np.linalg.norm(flow - ego_flow, axis=1) > threshold


@dataclass
class NetworkInput:
    """A pair after FlowMOT's preprocessing: what the network sees and what it is scored on."""

    pc1: np.ndarray
    pc2: np.ndarray
    flow: np.ndarray
    moving: np.ndarray | None
    instance: np.ndarray | None = None  # pc1's instance ids (-1: background), when known


def prepare_pair(
    pair: FlowPair,
    half_fov_deg: float = KITTI_HALF_FOV_DEG,
    margin_deg: float = DEFAULT_FOV_MARGIN_DEG,
    drop_ground: bool = True,
) -> NetworkInput:
    """Crop to the expanded FoV, drop ground and label moving points.

    Ground comes from the file's ``ground1/2``; a file without them gets
    ``flowmot.preprocess.ground_mask_ransac`` labels.
    """
    if pair.ground1 is None:
        pair.ground1 = ground_mask_ransac(pair.pos1)
    if pair.ground2 is None:
        pair.ground2 = ground_mask_ransac(pair.pos2)
    moving = None
    if pair.ground1 is not None:
        moving = moving_mask(pair.pos1, pair.flow, pair.ground1)
    if moving is None and pair.instance1 is not None:
        moving = moving_mask(pair.pos1, pair.flow, pair.instance1 < 0)
    keep1 = expanded_fov_mask(pair.pos1, half_fov_deg=half_fov_deg, margin_deg=margin_deg)
    keep2 = expanded_fov_mask(pair.pos2, half_fov_deg=half_fov_deg, margin_deg=margin_deg)
    if drop_ground and pair.ground1 is not None:
        keep1 &= ~pair.ground1
    if drop_ground and pair.ground2 is not None:
        keep2 &= ~pair.ground2
    return NetworkInput(
        pair.pos1[keep1],
        pair.pos2[keep2],
        pair.flow[keep1],
        None if moving is None else moving[keep1],
        None if pair.instance1 is None else pair.instance1[keep1],
    )


def sample_indices(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """k indices of n points: without replacement if n >= k, else all points plus repeats."""
    if n >= k:
        return rng.choice(n, k, replace=False)
    return np.concatenate([rng.permutation(n), rng.choice(n, k - n, replace=True)])


class FlowPairDataset(torch.utils.data.Dataset):
    """Training pairs: ``(pos1 (N,3), pos2 (N,3), flow (N,3), weight (N,))`` float32 tensors.

    ``weight`` is ``moving_weight`` on world-moving points and 1 elsewhere: moving points
    are ~15 % of a highway scene and their flow differs from the ego motion the rest
    shares, so up-weighting them in the loss keeps the network from regressing them
    towards the ego flow.

    Randomness (sampling, augmentation) depends only on ``(seed, epoch, index)``, so a run
    is reproducible and resumable whatever the number of loader workers. Augmentation
    (``augment=True``): one random rotation about z (|angle| <= ``yaw_deg``) and, with
    probability 1/2, a mirror y -> -y, applied to both frames and to the flow (rigid motions
    stay rigid, so the ground truth stays exact). ``ego_yaw_deg > 0`` adds, to half the pairs,
    a turn of frame 2 alone about the sensor's z axis (|angle| <= ``ego_yaw_deg``), as if the
    ego had yawed that much more between the scans: ``pos2 <- R pos2``,
    ``flow <- R (pos1 + flow) - pos1``, exact as well. It widens the ego yaw rates the
    network sees (highway-env's lane changes reach ~9 degrees a frame at 10 Hz).
    """

    def __init__(
        self,
        files: list[Path],
        n_points: int = FLOW_SAMPLE_POINTS,
        augment: bool = False,
        seed: int = 0,
        yaw_deg: float = 10.0,
        margin_deg: float = DEFAULT_FOV_MARGIN_DEG,
        moving_weight: float = 1.0,
        ego_yaw_deg: float = 0.0,
        ego_compensation: bool = False,
        ego_noise_m: float = 0.0,
        ego_noise_deg: float = 0.0,
        identity_prob: float = 0.0,
        range_noise_m: float = 0.0,
        beam_dropout: float = 0.0,
    ):
        self.files = list(files)
        self.ego_compensation = bool(ego_compensation)
        self.ego_noise_m, self.ego_noise_deg = float(ego_noise_m), float(ego_noise_deg)
        self.identity_prob = float(identity_prob)
        self.range_noise_m, self.beam_dropout = float(range_noise_m), float(beam_dropout)
        self.ego_yaw_deg = float(ego_yaw_deg)
        self.moving_weight = float(moving_weight)
        self.n_points = n_points
        self.augment = augment
        self.seed = seed
        self.yaw_deg = yaw_deg
        self.margin_deg = margin_deg
        self.epoch = 0
        self._cache: dict[int, NetworkInput] = {}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.files)

    def prepared(self, i: int) -> NetworkInput:
        if i not in self._cache:
            item = prepare_pair(load_pair(self.files[i]), margin_deg=self.margin_deg)
            if len(item.pc1) == 0 or len(item.pc2) == 0:
                raise InputError("no non-ground points in the field of view", self.files[i])
            if self.ego_compensation:
                item = ego_compensate(item, true_ego_pose(load_pair(self.files[i])))
            self._cache[i] = item
        return self._cache[i]

    def __getitem__(self, i: int):
        item = self.prepared(i)
        rng = np.random.default_rng([self.seed, self.epoch, i])
        src1, src2, flow_all = item.pc1, item.pc2, item.flow
        moving_all = item.moving
        if self.augment and self.identity_prob > 0 and rng.random() < self.identity_prob:
            # Identity pair: two independent draws of the same scan, true flow 0.
            src1, src2 = item.pc2, item.pc2
            flow_all, moving_all = np.zeros_like(item.pc2), None
        if self.augment and self.beam_dropout > 0:
            src2 = drop_beams(src2, self.beam_dropout, rng)
        i1 = sample_indices(len(src1), self.n_points, rng)
        i2 = sample_indices(len(src2), self.n_points, rng)
        p1, p2, f = src1[i1], src2[i2], flow_all[i1]
        weight = np.ones(len(i1), dtype=np.float32)
        if moving_all is not None:
            weight[moving_all[i1]] = self.moving_weight
        if self.augment and self.range_noise_m > 0:
            # Range noise on frame 2 only: pc1's truth (where its points go) is unchanged.
            sigma = rng.uniform(0.0, self.range_noise_m)
            rng_ = np.linalg.norm(p2, axis=1, keepdims=True)
            p2 = p2 * (1.0 + rng.normal(0.0, sigma, (len(p2), 1)) / np.maximum(rng_, 1e-3))
        if self.augment and (self.ego_noise_m > 0 or self.ego_noise_deg > 0):
            # Registration error: frame 1 moved by a small random rigid pose, its truth with it.
            yaw = math.radians(rng.normal(0.0, self.ego_noise_deg))
            step = rotation_z(yaw).astype(np.float32)
            shift = np.zeros(3, np.float32)
            shift[:2] = rng.normal(0.0, self.ego_noise_m, 2)
            if rng.random() < 0.1:  # now and then a gross error along the road
                shift[0] += rng.uniform(-0.5, 0.5)
            moved = p1 @ step.T + shift
            f, p1 = (p1 + f) - moved, moved
        if self.augment:
            angle = math.radians(rng.uniform(-self.yaw_deg, self.yaw_deg))
            rot = rotation_z(angle).astype(np.float32)
            if rng.random() < 0.5:
                rot = rot @ np.diag([1, -1, 1]).astype(np.float32)
            p1, p2, f = p1 @ rot.T, p2 @ rot.T, f @ rot.T
            if self.ego_yaw_deg > 0 and rng.random() < 0.5:
                angle = math.radians(rng.uniform(-self.ego_yaw_deg, self.ego_yaw_deg))
                turn = rotation_z(angle).astype(np.float32)
                p2, f = p2 @ turn.T, (p1 + f) @ turn.T - p1
        return (
            torch.from_numpy(np.ascontiguousarray(p1, dtype=np.float32)),
            torch.from_numpy(np.ascontiguousarray(p2, dtype=np.float32)),
            torch.from_numpy(np.ascontiguousarray(f, dtype=np.float32)),
            torch.from_numpy(weight),
        )


def true_ego_pose(pair: FlowPair) -> np.ndarray:
    """4x4 ego pose of a simulated pair from its truth: the rigid (Kabsch) fit that maps the
    static reference points (ground, else non-instance points) onto ``pos1 + flow``."""
    ref = pair.ground1 if pair.ground1 is not None and pair.ground1.sum() >= 3 else None
    if ref is None and pair.instance1 is not None:
        ref = pair.instance1 < 0
    pose = np.eye(4)
    if ref is None or ref.sum() < 3:
        return pose
    a = pair.pos1[ref].astype(np.float64)
    b = a + pair.flow[ref]
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    pose[:3, :3] = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    pose[:3, 3] = cb - pose[:3, :3] @ ca
    return pose


def ego_compensate(item: NetworkInput, pose: np.ndarray) -> NetworkInput:
    """pc1 moved by the ego ``pose`` (``T p1``), its truth the residual ``p1 + flow - T p1``.

    Exact: the points still land where they did. A network trained on such pairs predicts
    the residual (zero for the static world), so it carries no prior of the ego's speed.
    """
    moved = (item.pc1 @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
    return NetworkInput(moved, item.pc2, (item.pc1 + item.flow - moved).astype(np.float32),
                        item.moving, item.instance)


def drop_beams(points: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    """Points without a random ``share`` of 0.4-degree elevation bands (beam dropout)."""
    if len(points) == 0:
        return points
    elev = np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))
    band = np.floor(elev / 0.4).astype(np.int64)
    bands = np.unique(band)
    dropped = bands[rng.random(len(bands)) < rng.uniform(0.0, share)]
    keep = ~np.isin(band, dropped)
    return points[keep] if keep.sum() >= 16 else points
