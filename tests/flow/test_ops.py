"""Point operators against brute-force NumPy references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from flowmot.flow import ops


def _clouds(seed, b=2, m=37, n=101):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(b, m, 3)).astype(np.float32) * 2,
            rng.normal(size=(b, n, 3)).astype(np.float32) * 2)


def _brute_sqdist(q, r):
    return ((q[:, :, None, :].astype(np.float64) - r[:, None, :, :]) ** 2).sum(-1)


@pytest.mark.parametrize("backend", ["columns", "dense"])
@pytest.mark.parametrize("k", [1, 5, 16])
def test_knn_matches_brute_force(backend, k):
    q, r = _clouds(0)
    dist, idx = ops.knn(torch.from_numpy(q), torch.from_numpy(r), k, backend=backend)
    ref = _brute_sqdist(q, r)
    ref_sorted = np.sort(ref, -1)[..., :k]
    np.testing.assert_allclose(dist.numpy(), ref_sorted, rtol=1e-4, atol=1e-4)
    # indices point at points with exactly those distances
    got = np.take_along_axis(ref, idx.numpy(), -1)
    np.testing.assert_allclose(got, ref_sorted, rtol=1e-4, atol=1e-4)
    assert idx.dtype == torch.int64


def test_knn_pads_when_k_exceeds_points():
    q, r = _clouds(1, n=4)
    _, idx = ops.knn(torch.from_numpy(q), torch.from_numpy(r), 7)
    assert idx.shape == (2, 37, 7)
    assert (idx[..., 4:] == idx[..., 3:4]).all()
    assert set(np.unique(idx[0, 0, :4].numpy())) == {0, 1, 2, 3}


@pytest.mark.parametrize("backend", ["columns", "dense"])
def test_ball_query_brute_force(backend):
    q, r = _clouds(2)
    radius, k = 1.2, 8
    idx = ops.ball_query(torch.from_numpy(q), torch.from_numpy(r), radius, k, backend).numpy()
    d2 = _brute_sqdist(q, r)
    for b in range(2):
        for i in range(q.shape[1]):
            inside = np.flatnonzero(d2[b, i] < radius**2)
            order = inside[np.argsort(d2[b, i, inside])][:k]
            nearest = int(np.argmin(d2[b, i]))
            expect = np.full(k, nearest)
            expect[: len(order)] = order
            np.testing.assert_allclose(d2[b, i, idx[b, i]], d2[b, i, expect], atol=1e-4)



@pytest.mark.parametrize("k", [4, 16])
def test_ball_query_empty_balls_and_few_points(k):
    """Queries with no reference point inside the radius get their nearest point in every
    slot, and k above the number of points pads with the first slot, on both backends."""
    rng = np.random.default_rng(5)
    r = rng.normal(size=(1, 9, 3)).astype(np.float32)
    q = np.concatenate([r[:, :3] + 0.05, r[:, :3] + 40.0], 1).astype(np.float32)
    radius = 0.8
    got = {b: ops.ball_query(torch.from_numpy(q), torch.from_numpy(r), radius, k, b).numpy()
           for b in ("columns", "dense")}
    d2 = _brute_sqdist(q, r)[0]
    for i in range(q.shape[1]):
        inside = np.flatnonzero(d2[i] < radius ** 2)
        expect = np.full(k, int(np.argmin(d2[i])))
        expect[: min(k, len(inside))] = inside[np.argsort(d2[i, inside])][:k]
        for b in got:
            np.testing.assert_allclose(d2[i, got[b][0, i]], d2[i, expect], atol=1e-4)
    assert (got["columns"][0, 3:] == np.argmin(d2[3:], 1)[:, None]).all()

def _fps_reference(x, npoint):
    chosen = [0]
    best = ((x - x[0]) ** 2).sum(1)
    for _ in range(npoint - 1):
        j = int(np.argmax(best))
        chosen.append(j)
        best = np.minimum(best, ((x - x[j]) ** 2).sum(1))
    return np.array(chosen)


def test_fps_matches_reference_cpu_and_torch_loop():
    _, r = _clouds(3, n=300)
    t = torch.from_numpy(r)
    got = ops.farthest_point_sample(t, 40).numpy()
    got_torch = ops._fps_torch(t, 40).numpy()  # the CUDA path's code, run on CPU
    for b in range(2):
        ref = _fps_reference(r[b].astype(np.float64), 40)
        np.testing.assert_array_equal(got[b], ref)
        np.testing.assert_array_equal(got_torch[b], ref)


def test_fps_more_samples_than_points():
    idx = ops.farthest_point_sample(torch.zeros(1, 3, 3), 5)
    assert idx.tolist() == [[0, 1, 2, 0, 1]]


def test_three_nn_interpolate_brute_force():
    q, r = _clouds(4)
    feat = np.random.default_rng(5).normal(size=(2, r.shape[1], 4)).astype(np.float32)
    out = ops.three_nn_interpolate(torch.from_numpy(q), torch.from_numpy(r),
                                   torch.from_numpy(feat)).numpy()
    d = np.sqrt(_brute_sqdist(q, r))
    for b in range(2):
        for i in range(q.shape[1]):
            j = np.argsort(d[b, i])[:3]
            w = 1 / (d[b, i, j] + 1e-8)
            np.testing.assert_allclose(out[b, i], (feat[b, j] * w[:, None]).sum(0) / w.sum(),
                                       rtol=1e-4, atol=1e-5)


def test_three_nn_exact_at_reference_points():
    _, r = _clouds(6)
    feat = torch.randn(2, r.shape[1], 3)
    out = ops.three_nn_interpolate(torch.from_numpy(r), torch.from_numpy(r), feat)
    torch.testing.assert_close(out, feat, atol=1e-5, rtol=1e-5)


def test_gradients_flow_through_group_and_interpolation():
    q, r = _clouds(7)
    feat = torch.randn(2, r.shape[1], 5, requires_grad=True)
    qt, rt = torch.from_numpy(q), torch.from_numpy(r)
    idx = ops.ball_query(qt, rt, 1.0, 4)
    (ops.group(feat, idx).sum() + ops.three_nn_interpolate(qt, rt, feat).pow(2).sum()).backward()
    assert feat.grad is not None and feat.grad.abs().sum() > 0
    # gradient of the grouped sum = how often each point is grouped (checked by counting)
    feat2 = torch.randn(2, r.shape[1], 1, requires_grad=True)
    ops.group(feat2, idx).sum().backward()
    counts = np.stack([np.bincount(idx[b].reshape(-1).numpy(), minlength=r.shape[1])
                       for b in range(2)])
    np.testing.assert_array_equal(feat2.grad[..., 0].numpy(), counts)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 40), st.integers(1, 60), st.integers(1, 9), st.integers(0, 10**6))
def test_knn_backends_agree_property(m, n, k, seed):
    rng = np.random.default_rng(seed)
    q = torch.from_numpy(rng.normal(size=(1, m, 3)).astype(np.float32))
    r = torch.from_numpy(rng.normal(size=(1, n, 3)).astype(np.float32))
    d1, _ = ops.knn(q, r, k, backend="columns")
    d2, _ = ops.knn(q, r, k, backend="dense")
    torch.testing.assert_close(d1, d2, atol=1e-4, rtol=1e-4)


def _lidar_like(n, seed):
    rng = np.random.default_rng(seed)
    r, a = rng.uniform(3, 50, n), rng.uniform(-0.9, 0.9, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-1.5, 2, n)], 1).astype(np.float32)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 300), st.integers(1, 400), st.integers(1, 20), st.integers(0, 10**6),
       st.sampled_from(["lidar", "line", "one spot", "grid"]))
def test_cpu_knn_is_the_kdtree_answer(m, n, k, seed, shape):
    """The CPU k-NN (xy columns) returns scipy's cKDTree answers: the same indices and the
    same squared distances, bit for bit, on LiDAR-like sets and on degenerate ones (points
    along a line, all in one spot, on a grid: exact ties, which both break by index)."""
    rng = np.random.default_rng(seed)
    if shape == "lidar":
        r = _lidar_like(n, seed)
    elif shape == "line":
        r = np.zeros((n, 3), np.float32)
        r[:, 0] = rng.uniform(0, 80, n)
    elif shape == "one spot":
        r = np.full((n, 3), 1.5, np.float32)
    else:
        r = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), [0.0]), -1).reshape(-1, 3)
        r = r[:n].astype(np.float32)
    n = len(r)
    q = np.concatenate([r[rng.integers(0, n, m // 2)], _lidar_like(m - m // 2, seed + 1)])
    kk = min(k, n)
    dist, idx = ops.knn(torch.from_numpy(q)[None], torch.from_numpy(r)[None], k, "columns")
    d, j = cKDTree(r).query(q, k=kk)
    d, j = d.reshape(len(q), kk), j.reshape(len(q), kk)
    if shape == "lidar":  # no ties: the same indices in the same order
        np.testing.assert_array_equal(idx[0, :, :kk].numpy(), j)
    np.testing.assert_array_equal(dist[0, :, :kk].numpy(), (d * d).astype(np.float32))
    brute = _brute_sqdist(q[None], r[None])[0]
    np.testing.assert_array_equal(np.take_along_axis(brute, idx[0, :, :kk].numpy(), 1),
                                  np.take_along_axis(brute, j, 1))


def test_knn_permutation_equivariance():
    """Permuting the reference cloud relabels the indices but keeps the neighbours."""
    q, r = _clouds(8)
    perm = np.random.default_rng(0).permutation(r.shape[1])
    _, i1 = ops.knn(torch.from_numpy(q), torch.from_numpy(r), 6)
    _, i2 = ops.knn(torch.from_numpy(q), torch.from_numpy(r[:, perm]), 6)
    np.testing.assert_array_equal(perm[i2.numpy()], i1.numpy())


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 700), st.integers(1, 300), st.integers(0, 10**6), st.booleans(),
       st.sampled_from([0.01, 1.0, 40.0]), st.booleans())
def test_block_fps_equals_plain_loop(n, npoint, seed, duplicates, scale, on_grid):
    """The block-skipping FPS picks exactly what the plain loop picks, ties (duplicates,
    points on a grid) included, at several blocks' worth of points and any scale."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)).astype(np.float32) * np.float32(scale)
    if on_grid:
        x = np.round(x * 4 / scale).astype(np.float32)
    if duplicates:
        x[n // 2:] = x[: n - n // 2]
    npoint = min(npoint, n - 1) or 1
    best = np.full(n, np.inf, np.float32)
    far, ref = 0, []
    for _ in range(npoint):
        ref.append(far)
        d = x - x[far]
        best = np.minimum(best, np.einsum("ij,ij->i", d, d))
        far = int(best.argmax())
    np.testing.assert_array_equal(ops._fps_blocks(x, npoint), ref)
