"""Scene-flow estimators behind docs/architecture.md's seam ``estimate(pc1, pc2) -> (N1, 3)``.

All estimators take LiDAR-frame (N, 3) arrays and return float32 (N1, 3) flow in pc1's
order, and carry a ``cache_key`` string naming the estimator and (for FlowNet3D) the
checkpoint's content hash and sampling settings, so on-disk caches are keyed correctly.

Shared input handling: rows of pc1 or pc2 with NaN/inf coordinates are dropped with a
``RuntimeWarning``; the flow of every remaining pc1 point is returned in the original
order and dropped pc1 rows get zero flow. An empty pc1 gives a (0, 3) result; an empty pc2
(after dropping) gives zero flow.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from flowmot.errors import FlowMOTError, InputError
from flowmot.flow import ops
from flowmot.flow.checkpoint import SHIPPED, file_hash, load_checkpoint, model_from_checkpoint
from flowmot.flow.data import sample_indices
from flowmot.flow.model import FlowNet3D
from flowmot.registry import Registry

#: Flow estimators by name. Capabilities: ``needs_truth`` (needs the true flow of each pair
#: through ``provide``: only for simulated roots), ``learned`` (has a checkpoint).
ESTIMATORS: Registry[Estimator] = Registry("flow estimator", needs_truth=False, learned=False)


def _as_xyz(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] < 3:
        if a.size == 0:
            return np.zeros((0, 3), np.float32)
        raise InputError(f"{name} must be an (N, 3) array, got shape {a.shape}")
    return a[:, :3]


class Estimator:
    """Base class: input cleaning; subclasses implement ``_estimate`` on clean clouds."""

    cache_key: str = "estimator"

    def estimate(self, pc1, pc2) -> np.ndarray:
        """Flow (N1, 3) float32 of every pc1 point into pc2's frame."""
        pc1, pc2 = _as_xyz(pc1, "pc1"), _as_xyz(pc2, "pc2")
        ok1, ok2 = np.isfinite(pc1).all(1), np.isfinite(pc2).all(1)
        if not (ok1.all() and ok2.all()):
            warnings.warn(f"{self.cache_key}: dropping {int((~ok1).sum())} pc1 and "
                          f"{int((~ok2).sum())} pc2 points with NaN/inf coordinates "
                          "(their flow is zero)", RuntimeWarning, stacklevel=2)
        out = np.zeros((len(pc1), 3), np.float32)
        c1, c2 = pc1[ok1], pc2[ok2]
        if len(c1) and len(c2):
            out[ok1] = self._estimate(c1, c2)
        return out

    def _estimate(self, pc1: np.ndarray, pc2: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class ZeroEstimator(Estimator):
    """Zero flow everywhere (the 'nothing moves, no ego motion' baseline)."""

    cache_key = "zero"

    def _estimate(self, pc1, pc2):
        return np.zeros((len(pc1), 3), np.float32)


class NearestNeighbourEstimator(Estimator):
    """Each pc1 point moves to its nearest pc2 point (KD-tree)."""

    cache_key = "nn"

    def _estimate(self, pc1, pc2):
        _, j = cKDTree(pc2).query(pc1, k=1)
        return (pc2[j] - pc1).astype(np.float32)


class OracleEstimator(Estimator):
    """Ground-truth flow, registered per pc1 with :meth:`provide` (for ablations/eval)."""

    cache_key = "oracle"

    def __init__(self):
        self._truth: dict[bytes, np.ndarray] = {}

    @staticmethod
    def _key(pc1: np.ndarray) -> bytes:
        import hashlib
        return hashlib.sha1(np.ascontiguousarray(pc1, np.float32).tobytes()).digest()

    def provide(self, pc1, flow) -> None:
        """Register the true flow of the cloud ``pc1``."""
        pc1, flow = _as_xyz(pc1, "pc1"), np.asarray(flow, np.float32)
        if flow.shape != pc1.shape:
            raise InputError(f"oracle: flow shape {flow.shape} != pc1 shape {pc1.shape}")
        self._truth = {self._key(pc1): flow}  # one pair at a time

    def estimate(self, pc1, pc2) -> np.ndarray:
        pc1 = _as_xyz(pc1, "pc1")
        flow = self._truth.get(self._key(pc1))
        if flow is None:
            raise FlowMOTError("oracle: no ground truth provided for this pc1 (call provide())")
        return flow.copy()


class FlowNet3DEstimator(Estimator):
    """FlowNet3D on full-size clouds: sample, predict, propagate to every input point.

    ``n_points`` points are drawn at random from each cloud (without replacement; with
    repeats only if a cloud is smaller), the network predicts their flow, and every pc1
    point gets the inverse-distance-weighted flow of its 3 nearest sampled pc1 points
    (exactly the network's output for sampled points). The draw uses a fresh
    ``np.random.default_rng(seed)`` per call, so results are deterministic given the seed
    and input order; a permuted input gives a different draw (sampling noise, not bias).
    ``shuffle_times > 1`` averages that many draws (FlowNet3D's evaluation trick).
    """

    def __init__(self, model: FlowNet3D, n_points: int = 6000, seed: int = 0,
                 device: str = "cpu", checkpoint_hash: str = "untracked",
                 shuffle_times: int = 1, ego_compensation: bool = False):
        self.model = model.to(device).eval()
        self.ego_compensation = ego_compensation
        self.last_status = "ok"
        self.n_points, self.seed, self.shuffle_times = n_points, seed, shuffle_times
        self.device = torch.device(device)
        self.cache_key = f"flownet3d-{checkpoint_hash}-n{n_points}-s{seed}-x{shuffle_times}"
        if ego_compensation:
            self.cache_key += "-ec"

    @torch.no_grad()
    def _estimate(self, pc1, pc2):
        if not self.ego_compensation:
            return self._network_flow(pc1, pc2)
        from flowmot.flow.icp import ego_pose

        self.last_status = "ok"
        pose, ok = ego_pose(pc1, pc2)
        if not ok:
            self.last_status = "registration-failed"
            warnings.warn(f"{self.cache_key}: ego registration did not converge; the network "
                          "sees the uncompensated pair", RuntimeWarning, stacklevel=3)
        moved = (pc1 @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
        return (moved - pc1) + self._network_flow(moved, pc2)

    def _network_flow(self, pc1, pc2):
        rng = np.random.default_rng(self.seed)
        total = np.zeros((len(pc1), 3), np.float64)
        for _ in range(self.shuffle_times):
            i1 = sample_indices(len(pc1), self.n_points, rng)
            i2 = sample_indices(len(pc2), self.n_points, rng)
            p1 = torch.from_numpy(pc1[i1]).unsqueeze(0).to(self.device)
            p2 = torch.from_numpy(pc2[i2]).unsqueeze(0).to(self.device)
            flow_s = self.model(p1, p2)[0].float().cpu().numpy()
            total += _propagate(pc1[i1], flow_s, pc1)
        return (total / self.shuffle_times).astype(np.float32)


def _propagate(src_xyz: np.ndarray, src_flow: np.ndarray, dst_xyz: np.ndarray) -> np.ndarray:
    """Inverse-distance 3-NN interpolation of flow from sampled points to all points.

    Repeated samples are dropped first, so a point drawn twice does not count twice.
    """
    uniq, first = np.unique(src_xyz, axis=0, return_index=True)
    flow = ops.three_nn_interpolate(
        torch.from_numpy(np.ascontiguousarray(dst_xyz))[None],
        torch.from_numpy(uniq)[None],
        torch.from_numpy(np.ascontiguousarray(src_flow[first]))[None],
    )
    return flow[0].numpy()


def make_flownet3d(checkpoint: str | Path | None = None, device: str = "cpu",
                   n_points: int = 6000, seed: int = 0, shuffle_times: int = 1,
                   **_: object) -> FlowNet3DEstimator:
    """FlowNet3D from ``checkpoint`` (default: the shipped ``flownet3d_sim.pt``)."""
    path = Path(checkpoint) if checkpoint is not None else SHIPPED
    if not path.exists():
        raise InputError("FlowNet3D checkpoint not found; train one with `python -m flowmot "
                         "train-flow --data ROOT --out CKPT` and pass --checkpoint CKPT", path)
    if device == "cuda" and not torch.cuda.is_available():
        raise InputError("CUDA requested but not available")
    ckpt = load_checkpoint(path)
    model = model_from_checkpoint(ckpt, path)
    ego = bool(ckpt.get("train_config", {}).get("ego_compensation", False))
    return FlowNet3DEstimator(model, n_points=n_points, seed=seed, device=device,
                              checkpoint_hash=file_hash(path), shuffle_times=shuffle_times,
                              ego_compensation=ego)


ESTIMATORS.register("flownet3d", make_flownet3d, learned=True,
                    summary="FlowNet3D (shipped or --checkpoint), sampled and propagated")
ESTIMATORS.register("icp", lambda **_: __import__("flowmot.flow.icp", fromlist=["x"]).make_icp(),
                    summary="training-free: KISS-ICP ego registration + per-cluster rigid ICP")
ESTIMATORS.register("nn", lambda **_: NearestNeighbourEstimator(),
                    summary="each point moves to its nearest neighbour in the next scan")
ESTIMATORS.register("zero", lambda **_: ZeroEstimator(), summary="zero flow everywhere")
ESTIMATORS.register("oracle", lambda **_: OracleEstimator(), needs_truth=True,
                    summary="ground-truth flow of simulated roots (scene_flow/*.npz)")


def make_estimator(name: str, checkpoint: str | Path | None = None, device: str = "cpu",
                   n_points: int = 6000, seed: int = 0, shuffle_times: int = 1) -> Estimator:
    """Build a registered estimator by name (see ``ESTIMATORS.names()``).

    Options an estimator does not use are ignored (only FlowNet3D reads ``checkpoint``,
    ``device``, ``n_points``, ``seed`` and ``shuffle_times``).
    """
    return ESTIMATORS.create(name, checkpoint=checkpoint, device=device, n_points=n_points,
                             seed=seed, shuffle_times=shuffle_times)
