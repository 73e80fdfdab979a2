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
        n_points: int = 6000,
        augment: bool = False,
        seed: int = 0,
        yaw_deg: float = 10.0,
        margin_deg: float = DEFAULT_FOV_MARGIN_DEG,
        moving_weight: float = 1.0,
        ego_yaw_deg: float = 0.0,
    ):
        self.files = list(files)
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
            self._cache[i] = item
        return self._cache[i]

    def __getitem__(self, i: int):
        item = self.prepared(i)
        rng = np.random.default_rng([self.seed, self.epoch, i])
        i1 = sample_indices(len(item.pc1), self.n_points, rng)
        i2 = sample_indices(len(item.pc2), self.n_points, rng)
        p1, p2, f = item.pc1[i1], item.pc2[i2], item.flow[i1]
        weight = np.ones(len(i1), dtype=np.float32)
        if item.moving is not None:
            weight[item.moving[i1]] = self.moving_weight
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
