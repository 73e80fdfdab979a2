"""FlowNet3D's forward pass against a brute-force float64 computation of every layer.

The reference builds each layer the way the paper writes it: the plain farthest-point
loop, neighbours by sorting all pairwise distances, the explicit concatenation of grouped
features, and Linear -> BatchNorm (running statistics) -> ReLU, in float64. The model
instead factorises first layers, folds BatchNorm into the Linear, gathers with one index
and, asked for some points only (``at``), computes its last layers there only; none of
that may change the flow beyond float32 noise: 1e-4 m on a real KITTI pair.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flowmot.flow.model import FlowNet3D, SharedMLP
from flowmot.flow.train import model_config

SAMPLE = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
          / "kitti-raw-2011_09_26-sample")


def _fps(x: np.ndarray, npoint: int) -> np.ndarray:
    """The plain float32 farthest-point loop, from index 0 (as the CUDA op)."""
    if npoint >= len(x):
        return np.arange(npoint) % len(x)
    best = np.full(len(x), np.inf, np.float32)
    far, out = 0, []
    for _ in range(npoint):
        out.append(far)
        d = x - x[far]
        best = np.minimum(best, np.einsum("ij,ij->i", d, d))
        far = int(best.argmax())
    return np.array(out)


def _knn(q: np.ndarray, r: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances and indices of the k nearest (nearest first; padded by the last)."""
    q, r = q.astype(np.float64), r.astype(np.float64)
    d = np.maximum((q * q).sum(1)[:, None] + (r * r).sum(1)[None] - 2.0 * q @ r.T, 0.0)
    if k < d.shape[1]:  # the k smallest (a partition), then sorted among themselves
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        idx = np.take_along_axis(part, np.argsort(np.take_along_axis(d, part, 1), 1), 1)
    else:
        idx = np.argsort(d, axis=1, kind="stable")
    if idx.shape[1] < k:
        idx = np.concatenate([idx, np.repeat(idx[:, -1:], k - idx.shape[1], 1)], 1)
    return np.take_along_axis(d, idx, 1), idx


def _mlp(mlp: SharedMLP, x: np.ndarray) -> np.ndarray:
    shape = x.shape[:-1]
    x = x.reshape(-1, x.shape[-1])
    for i in range(0, len(mlp.layers), 3):
        lin, bn = mlp.layers[i], mlp.layers[i + 1]
        w, b = (t.detach().double().numpy() for t in (lin.weight, lin.bias))
        mean, var, gamma, beta = (t.detach().double().numpy() for t in
                                  (bn.running_mean, bn.running_var, bn.weight, bn.bias))
        x = np.maximum((x @ w.T + b - mean) / np.sqrt(var + bn.eps) * gamma + beta, 0.0)
    return x.reshape(*shape, x.shape[-1])


def _set_conv(layer, xyz, feat):
    s = layer.spec
    centres = xyz[_fps(xyz, s.npoint)]
    d, idx = _knn(centres, xyz, s.nsample)
    idx = np.where(d >= s.radius ** 2, idx[:, :1], idx)
    group = xyz[idx] - centres[:, None]
    if feat is not None:
        group = np.concatenate([group, feat[idx]], -1)
    return centres, _mlp(layer.mlp, group).max(1)


def _flow_embedding(fe, xyz1, feat1, xyz2, feat2):
    _, idx = _knn(xyz1, xyz2, fe.nsample)
    f1 = np.repeat(feat1[:, None], fe.nsample, 1)
    return _mlp(fe.mlp, np.concatenate([feat2[idx], f1, xyz2[idx] - xyz1[:, None]], -1)).max(1)


def _up_conv(up, fine, coarse, coarse_feat, skip):
    _, idx = _knn(fine, coarse, up.nsample)
    group = np.concatenate([coarse_feat[idx], coarse[idx] - fine[:, None]], -1)
    x = _mlp(up.mlp, group).max(1)
    return _mlp(up.mlp2, np.concatenate([x, skip], -1))


def reference_flow(model: FlowNet3D, pos1: np.ndarray, pos2: np.ndarray) -> np.ndarray:
    """FlowNet3D's flow of every ``pos1`` point (N1, 3), layer by layer in float64."""
    centre = torch.from_numpy(pos1).mean(0, keepdim=True)  # the model's float32 centring
    p1 = (torch.from_numpy(pos1) - centre).numpy()
    p2 = (torch.from_numpy(pos2) - centre).numpy()
    l1_xyz1, l1_f1 = _set_conv(model.sa1, p1, None)
    l2_xyz1, l2_f1 = _set_conv(model.sa2, l1_xyz1, l1_f1)
    l1_xyz2, l1_f2 = _set_conv(model.sa1, p2, None)
    l2_xyz2, l2_f2 = _set_conv(model.sa2, l1_xyz2, l1_f2)
    emb = _flow_embedding(model.fe, l2_xyz1, l2_f1, l2_xyz2, l2_f2)
    l3_xyz, l3_f = _set_conv(model.sa3, l2_xyz1, emb)
    l4_xyz, l4_f = _set_conv(model.sa4, l3_xyz, l3_f)
    u3 = _up_conv(model.up1, l3_xyz, l4_xyz, l4_f, l3_f)
    u2 = _up_conv(model.up2, l2_xyz1, l3_xyz, u3, np.concatenate([l2_f1, emb], -1))
    u1 = _up_conv(model.up3, l1_xyz1, l2_xyz1, u2, l1_f1)
    d, idx = _knn(p1, l1_xyz1, 3)
    w = 1.0 / (np.sqrt(d) + 1e-8)
    x = (u1[idx] * (w / w.sum(1, keepdims=True))[..., None]).sum(1)
    x = _mlp(model.head, _mlp(model.fp, x))
    out = model.out
    return x @ out.weight.detach().double().numpy().T + out.bias.detach().double().numpy()


def _with_random_statistics(model: FlowNet3D, seed: int) -> FlowNet3D:
    """Non-trivial BatchNorm statistics and affine terms, so that folding them is tested."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g))
            m.running_var.copy_(torch.rand(n, generator=g) * 3 + 0.2)
            m.weight.data.copy_(torch.randn(n, generator=g))
            m.bias.data.copy_(torch.randn(n, generator=g))
    return model.eval()


def _predict(model, pos1, pos2, at=None):
    with torch.inference_mode():
        return model(torch.from_numpy(pos1)[None], torch.from_numpy(pos2)[None],
                     at=None if at is None else torch.from_numpy(at)[None])[0].double().numpy()


def test_tiny_model_with_random_statistics_equals_the_reference():
    torch.manual_seed(0)
    model = _with_random_statistics(FlowNet3D(model_config("tiny")), 1)
    rng = np.random.default_rng(2)
    pos1 = (rng.normal(size=(700, 3)) * [8, 8, 1]).astype(np.float32)
    pos2 = (pos1 + rng.normal(scale=0.2, size=pos1.shape)).astype(np.float32)
    ref = reference_flow(model, pos1, pos2)
    np.testing.assert_allclose(_predict(model, pos1, pos2), ref, atol=1e-4,
                               rtol=1e-4)
    at = np.sort(rng.choice(700, 60, replace=False))
    np.testing.assert_allclose(_predict(model, pos1, pos2, at), ref[at], atol=1e-4, rtol=1e-4)


@pytest.mark.skipif(not SAMPLE.is_dir(), reason="no shared KITTI raw sample")
def test_shipped_model_on_a_real_pair_equals_the_reference():
    """The shipped checkpoint on two consecutive HDL-64E scans (non-ground points of the
    expanded view, 6000 sampled from each as the estimator does): within 1e-4 m
    everywhere, and the same at a queried subset."""
    from flowmot.flow.checkpoint import SHIPPED, load_checkpoint, model_from_checkpoint
    from flowmot.flow.data import sample_indices
    from flowmot.kitti.raw import RawDrive
    from flowmot.preprocess import FLOW_SAMPLE_POINTS, flow_input_points

    drive = RawDrive(SAMPLE)
    clouds = [flow_input_points(drive.points(i)[:, :3]).astype(np.float32) for i in (0, 1)]
    rng = np.random.default_rng(0)
    pos1, pos2 = (c[sample_indices(len(c), FLOW_SAMPLE_POINTS, rng)] for c in clouds)
    model = model_from_checkpoint(load_checkpoint(SHIPPED), SHIPPED).eval()
    ref = reference_flow(model, pos1, pos2)
    assert np.abs(_predict(model, pos1, pos2) - ref).max() < 1e-4
    at = np.flatnonzero(np.linalg.norm(pos1[:, :2] - pos1[0, :2], axis=1) < 8.0)
    assert 50 < len(at) < len(pos1) // 2
    assert np.abs(_predict(model, pos1, pos2, at) - ref[at]).max() < 1e-4
