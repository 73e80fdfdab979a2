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
from typing import TYPE_CHECKING

import numpy as np

from flowmot.errors import FlowMOTError, InputError
from flowmot.flow.base import Estimator, as_xyz, query_mask, same_cloud
from flowmot.preprocess import FLOW_SAMPLE_POINTS
from flowmot.registry import Registry

if TYPE_CHECKING:  # torch is imported where it is used, so the registry loads fast
    from flowmot.flow.model import FlowNet3D

#: Flow estimators by name; ``flowmot track --flow`` offers every one without
#: ``needs_truth``. Capabilities:
#:
#: - ``needs_truth``: needs the true flow of each pair through ``provide`` (simulated pairs
#:   only; for ``flowmot eval-flow``, never for tracking);
#: - ``needs_labels``: needs ground-truth boxes and ids of both frames;
#: - ``needs_poses``: needs the world-from-LiDAR pose of both frames (ego motion);
#: - ``per_pair``: the object built is a maker with ``for_pair(prev, frame)`` returning
#:   the pair's estimator, not an estimator of any two clouds;
#: - ``learned``: has a checkpoint.
#:
#: The two oracles: ``oracle`` is the *box oracle* (flow from labelled boxes and ego
#: motion, any labelled root, :class:`flowmot.flow.oracle.BoxOracle`); ``truth`` replays
#: the simulator's exact per-point flow (:class:`TruthEstimator`).
ESTIMATORS: Registry[Estimator] = Registry(
    "flow estimator", needs_truth=False, needs_labels=False, needs_poses=False,
    per_pair=False, learned=False)


class ZeroEstimator(Estimator):
    """Zero flow everywhere (the 'nothing moves, no ego motion' baseline)."""

    cache_key = "zero"

    def _estimate(self, pc1, pc2):
        return np.zeros((len(pc1), 3), np.float32)

    def _estimate_at(self, pc1, pc2, rows):
        return np.zeros((len(rows), 3), np.float32)


class NearestNeighbourEstimator(Estimator):
    """Each pc1 point moves to its nearest pc2 point (KD-tree)."""

    cache_key = "nn"

    def _estimate(self, pc1, pc2):
        from scipy.spatial import cKDTree

        _, j = cKDTree(pc2).query(pc1, k=1)
        return (pc2[j] - pc1).astype(np.float32)

    def _estimate_at(self, pc1, pc2, rows):
        return self._estimate(pc1[rows], pc2)


class TruthEstimator(Estimator):
    """The simulator's true flow, registered per pc1 with :meth:`provide` (for eval-flow).

    Registered as ``truth``; not the box oracle ``oracle`` that tracking uses.
    """

    cache_key = "truth"

    def __init__(self):
        self._truth: dict[bytes, np.ndarray] = {}

    @staticmethod
    def _key(pc1: np.ndarray) -> bytes:
        import hashlib
        return hashlib.sha1(np.ascontiguousarray(pc1, np.float32).tobytes()).digest()

    def provide(self, pc1, flow) -> None:
        """Register the true flow of the cloud ``pc1``."""
        pc1, flow = as_xyz(pc1, "pc1"), np.asarray(flow, np.float32)
        if flow.shape != pc1.shape:
            raise InputError(f"truth: flow shape {flow.shape} != pc1 shape {pc1.shape}")
        self._truth = {self._key(pc1): flow}  # one pair at a time

    def estimate(self, pc1, pc2, query=None) -> np.ndarray:
        pc1 = as_xyz(pc1, "pc1")
        flow = self._truth.get(self._key(pc1))
        if flow is None:
            raise FlowMOTError("truth: no ground truth provided for this pc1 (call provide())")
        flow = flow.copy()
        if query is not None:
            flow[~query_mask(query, len(pc1))] = np.nan
        return flow


class FlowNet3DEstimator(Estimator):
    """FlowNet3D on full-size clouds: sample, predict, propagate to every input point.

    ``n_points`` points are drawn at random from each cloud (without replacement; with
    repeats only if a cloud is smaller), the network predicts their flow, and every pc1
    point gets the inverse-distance-weighted flow of its 3 nearest sampled pc1 points
    (exactly the network's output for sampled points). The draw uses a fresh
    ``np.random.default_rng(seed)`` per call, so results are deterministic given the seed
    and input order; a permuted input gives a different draw (sampling noise, not bias).
    ``shuffle_times > 1`` averages that many draws (FlowNet3D's evaluation trick).

    With ``ego_compensation`` (the checkpoint predicts the residual after the odometry's
    ego motion) and ``refine``, each object's flow is then refined rigidly
    (:class:`flowmot.flow.refine.RigidRefiner`); ``last_ego`` is the ego pose used.
    """

    def __init__(self, model: FlowNet3D, n_points: int = FLOW_SAMPLE_POINTS, seed: int = 0,
                 device: str = "auto", checkpoint_hash: str = "untracked",
                 shuffle_times: int = 1, ego_compensation: bool = False,
                 refine: bool = True):
        import torch

        device = torch_device(device)
        self.model = model.to(device).eval()
        self.ego_compensation = ego_compensation
        self.refiner = None
        if ego_compensation:  # kiss-icp loads only for checkpoints that need it
            from flowmot.flow.odometry import Odometry
            self.odometry = Odometry(planar=True)
            if refine:
                from flowmot.flow.refine import RigidRefiner
                self.refiner = RigidRefiner()
        self.last_status = "ok"
        self.n_points, self.seed, self.shuffle_times = n_points, seed, shuffle_times
        self.device = torch.device(device)
        self.cache_key = f"flownet3d-{checkpoint_hash}-n{n_points}-s{seed}-x{shuffle_times}"
        if self.refiner is not None:
            self.cache_key += "-rr1"  # per-object rigid refinement
        if ego_compensation:
            self.cache_key += "-eco2"  # ego by odometry (version 2: the map is the previous scan)

    def _estimate(self, pc1, pc2):
        return self._flow(pc1, pc2, None)

    def _estimate_at(self, pc1, pc2, rows):
        return self._flow(pc1, pc2, rows)

    def _flow(self, pc1: np.ndarray, pc2: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """Flow of every pc1 point, or of the points ``rows`` only: the same draw and the
        same network pass (so the same flow there), propagated to those rows alone; an
        empty query skips the network (the ego motion is still registered, so the
        odometry sees every pair)."""
        n = len(pc1) if rows is None else len(rows)
        self.last_status = "ok"
        if same_cloud(pc1, pc2):  # a repeated scan: zero flow, flagged (as icp)
            self.last_status = "identical"
            return np.zeros((n, 3), np.float32)
        moved, columns2 = pc1, None
        self.last_ego = np.eye(4)
        if self.ego_compensation:
            from flowmot.flow.odometry import cloud_columns
            columns2 = cloud_columns(pc2)  # pc2's columns for the odometry and refinement
            pose, ok = self.odometry.register(pc1, pc2, columns2=columns2)
            self.last_ego = pose
            if not ok:
                self.last_status = "registration-failed"
                warnings.warn(f"{self.cache_key}: ego registration did not converge; the "
                              "network sees the uncompensated pair", RuntimeWarning,
                              stacklevel=4)
            moved = (pc1 @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
        if self.refiner is not None:
            return self._refined_flow(pc1, moved, pc2, rows, columns2)
        ego = moved - pc1 if rows is None else moved[rows] - pc1[rows]
        if n == 0:
            return ego
        return ego + self._network_flow(moved, pc2, rows)

    def _refined_flow(self, pc1: np.ndarray, moved: np.ndarray, pc2: np.ndarray,
                      rows: np.ndarray | None, columns2) -> np.ndarray:
        """Network flow refined per object (:class:`flowmot.flow.refine.RigidRefiner`).
        With a query the network is asked for the queried rows and the fitting rows of
        the clusters holding them (all the refinement reads), so the queried rows get the
        whole-cloud flow."""
        clusters = self.refiner.clusters(moved, rows)
        if rows is None:
            needed = np.arange(len(pc1))
        elif len(rows) == 0:
            return np.zeros((0, 3), np.float32)
        else:
            needed = np.unique(np.concatenate(
                [rows, *(self.refiner.fitting_rows(m) for m in clusters)]))
        flow = np.full((len(pc1), 3), np.nan)
        flow[needed] = moved[needed] - pc1[needed] + self._network_flow(moved, pc2, needed)
        flow = self.refiner.refine(pc1, moved, pc2, self.last_ego, flow, clusters,
                                   columns2=columns2)
        return (flow if rows is None else flow[rows]).astype(np.float32)

    def _network_flow(self, pc1, pc2, rows=None):
        import torch

        from flowmot.flow.data import sample_indices

        rng = np.random.default_rng(self.seed)
        targets = pc1 if rows is None else pc1[rows]
        total = np.zeros((len(targets), 3), np.float64)
        for _ in range(self.shuffle_times):
            i1 = sample_indices(len(pc1), self.n_points, rng)
            i2 = sample_indices(len(pc2), self.n_points, rng)
            needed, weights, nearest = _propagation(pc1[i1], targets)
            with torch.inference_mode():
                flow_s = self.model(torch.from_numpy(pc1[i1])[None].to(self.device),
                                    torch.from_numpy(pc2[i2])[None].to(self.device),
                                    at=torch.from_numpy(needed)[None].to(self.device))
            flow_s = flow_s[0].float().cpu().numpy()
            total += np.einsum("tk,tkc->tc", weights, flow_s[nearest])
        return (total / self.shuffle_times).astype(np.float32)


def _propagation(src_xyz: np.ndarray, dst_xyz: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How flow is propagated from sampled points to all points: inverse-distance 3-NN.

    Returns ``needed`` (the sampled points any destination interpolates from, indices into
    ``src_xyz``), and per destination point the ``weights`` (D, k) and the ``nearest``
    (D, k) positions in ``needed``, so that ``flow_dst = sum_k weights * flow[needed][nearest]``.
    Repeated samples are dropped first, so a point drawn twice does not count twice; the
    network is asked for the flow of ``needed`` only.
    """
    import torch

    from flowmot.flow import ops

    rows_as_bytes = np.ascontiguousarray(src_xyz, np.float32).view(np.dtype((np.void, 12)))
    _, first = np.unique(rows_as_bytes.ravel(), return_index=True)  # 3x faster than axis=0
    distinct = np.sort(first)
    dist, idx = ops.knn(torch.from_numpy(np.ascontiguousarray(dst_xyz))[None],
                        torch.from_numpy(src_xyz[distinct])[None], min(3, len(distinct)))
    used, nearest = np.unique(idx[0].numpy(), return_inverse=True)
    weights = ops.inverse_distance_weights(dist)[0].numpy()
    return distinct[used], weights, nearest.reshape(idx.shape[1:])


def torch_device(device: str = "auto") -> str:
    """The torch device FlowNet3D runs on: ``"auto"`` is CUDA when torch sees a GPU, else the
    CPU; ``"cuda"`` without a GPU is an InputError. Every step of the estimator runs on
    either (``flowmot.flow.ops`` picks its neighbour search by the tensors' device)."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"--device {device}: CUDA requested but torch sees no GPU "
                         "(use auto or cpu)")
    return device


def make_flownet3d(checkpoint: str | Path | None = None, device: str = "auto",
                   n_points: int = FLOW_SAMPLE_POINTS, seed: int = 0, shuffle_times: int = 1,
                   refine: bool = True, **_: object) -> FlowNet3DEstimator:
    """FlowNet3D from ``checkpoint`` (default: the shipped ``flownet3d_ego.pt``) on
    ``device`` (:func:`torch_device`); an ego-compensated checkpoint's flow is refined per
    object (``refine``, :class:`flowmot.flow.refine.RigidRefiner`)."""
    from flowmot.flow.checkpoint import (
        SHIPPED,
        file_hash,
        load_checkpoint,
        model_from_checkpoint,
    )

    path = Path(checkpoint) if checkpoint is not None else SHIPPED
    if not path.exists():
        raise InputError("FlowNet3D checkpoint not found; train one with `python -m flowmot "
                         "train-flow --data ROOT --out CKPT` and pass --checkpoint CKPT", path)
    device = torch_device(device)
    ckpt = load_checkpoint(path)
    model = model_from_checkpoint(ckpt, path)
    ego = bool(ckpt.get("train_config", {}).get("ego_compensation", False))
    return FlowNet3DEstimator(model, n_points=n_points, seed=seed, device=device,
                              checkpoint_hash=file_hash(path), shuffle_times=shuffle_times,
                              ego_compensation=ego, refine=refine)


ESTIMATORS.register("flownet3d", make_flownet3d, learned=True,
                    summary="FlowNet3D (shipped ego-compensated checkpoint or --checkpoint), "
                    "sampled and propagated")
def _icp(**_: object):
    from flowmot.flow.icp import make_icp  # kiss-icp and scikit-learn load on first use

    return make_icp()


ESTIMATORS.register("icp", _icp,
                    summary="training-free: KISS-ICP ego registration + per-cluster rigid ICP")
ESTIMATORS.register("nn", lambda **_: NearestNeighbourEstimator(),
                    summary="each point moves to its nearest neighbour in the next scan")
ESTIMATORS.register("zero", lambda **_: ZeroEstimator(), summary="zero flow everywhere")
def _box_oracle(**_: object):
    from flowmot.flow.oracle import BoxOracle

    return BoxOracle()


ESTIMATORS.register("oracle", _box_oracle, needs_labels=True, needs_poses=True,
                    per_pair=True, summary="box oracle: points move with their labelled box; "
                    "the rest by the ego motion (label_02 + oxts)")
ESTIMATORS.register("truth", lambda **_: TruthEstimator(), needs_truth=True,
                    summary="the simulator's exact flow of simulated pairs (scene_flow/*.npz)")


def make_estimator(name: str, checkpoint: str | Path | None = None, device: str = "auto",
                   n_points: int = FLOW_SAMPLE_POINTS, seed: int = 0,
                   shuffle_times: int = 1) -> Estimator:
    """Build a registered estimator by name (see ``ESTIMATORS.names()``).

    Options an estimator does not use are ignored (only FlowNet3D reads ``checkpoint``,
    ``device``, ``n_points``, ``seed`` and ``shuffle_times``). A ``per_pair`` entry (the
    box oracle) returns its maker (``for_pair(prev, frame)``); the tracking pipeline wraps
    either kind with ``flowmot.online.flow_source``.
    """
    return ESTIMATORS.create(name, checkpoint=checkpoint, device=device, n_points=n_points,
                             seed=seed, shuffle_times=shuffle_times)


def tracking_flows() -> tuple[str, ...]:
    """Registered estimators a tracker can use: all but those needing the true flow."""
    return ESTIMATORS.names(needs_truth=False)
