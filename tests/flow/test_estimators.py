"""Estimators: contract, bad input, baselines, FlowNet3D propagation and determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowmot.errors import FlowMOTError, InputError
from flowmot.flow.checkpoint import save_checkpoint
from flowmot.flow.estimators import FlowNet3DEstimator, _propagation, make_estimator
from flowmot.flow.model import FlowNet3D
from flowmot.flow.train import model_config


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    model = FlowNet3D(model_config("tiny"))
    path = tmp_path_factory.mktemp("ck") / "tiny.pt"
    save_checkpoint(path, {"model_config": model.config.to_dict(),
                           "state_dict": model.state_dict(), "epoch": 0})
    return path


def _clouds(n1=500, n2=450, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n1, 3)).astype(np.float32) * 5,
            rng.normal(size=(n2, 3)).astype(np.float32) * 5)


@pytest.mark.parametrize("name", ["zero", "nn", "icp", "flownet3d"])
def test_contract(name, tiny_ckpt):
    est = make_estimator(name, tiny_ckpt if name == "flownet3d" else None, n_points=256)
    pc1, pc2 = _clouds()
    out = est.estimate(pc1, pc2)
    assert out.shape == (500, 3) and out.dtype == np.float32
    assert isinstance(est.cache_key, str) and est.cache_key.startswith(name)
    # empty clouds: zero flow, no crash
    assert est.estimate(np.zeros((0, 3)), pc2).shape == (0, 3)
    assert (est.estimate(pc1, np.zeros((0, 3))) == 0).all()
    # NaN rows: warning, zero flow for them, the rest as without them
    bad = pc1.copy()
    bad[[3, 10]] = np.nan
    bad[20, 1] = np.inf
    with pytest.warns(RuntimeWarning, match="NaN/inf"):
        got = est.estimate(bad, pc2)
    keep = np.isfinite(bad).all(1)
    assert (got[~keep] == 0).all()
    np.testing.assert_allclose(got[keep], est.estimate(bad[keep], pc2), atol=1e-6)


def test_nn_baseline_exact():
    far = np.c_[np.arange(10) * 10.0 + 100, np.zeros((10, 2))]  # in both clouds: flow 0
    pc1 = np.r_[[[0.0, 0, 0], [10.0, 0, 0]], far].astype(np.float32)
    pc2 = np.r_[[[1.0, 0, 0], [10.0, 2, 0], [50, 50, 50]], far].astype(np.float32)
    flow = make_estimator("nn").estimate(pc1, pc2)
    np.testing.assert_allclose(flow, np.r_[[[1, 0, 0], [0, 2, 0]], np.zeros((10, 3))])


def test_truth_returns_provided_truth():
    est = make_estimator("truth")
    pc1, pc2 = _clouds()
    with pytest.raises(FlowMOTError):
        est.estimate(pc1, pc2)
    flow = np.ones_like(pc1)
    est.provide(pc1, flow)
    np.testing.assert_array_equal(est.estimate(pc1, pc2), flow)


def test_flownet3d_deterministic_and_hash_keyed(tiny_ckpt, tmp_path):
    pc1, pc2 = _clouds(3000, 3000)
    est = make_estimator("flownet3d", tiny_ckpt, n_points=512, seed=3)
    a, b = est.estimate(pc1, pc2), est.estimate(pc1, pc2)
    np.testing.assert_array_equal(a, b)
    assert "s3" in est.cache_key and "n512" in est.cache_key
    other = tmp_path / "other.pt"
    torch.manual_seed(1)
    m = FlowNet3D(model_config("tiny"))
    save_checkpoint(other, {"model_config": m.config.to_dict(), "state_dict": m.state_dict()})
    assert make_estimator("flownet3d", other, n_points=512, seed=3).cache_key != est.cache_key


@pytest.mark.parametrize("name", ["flownet3d", "icp"])
def test_a_repeated_scan_gets_zero_flow_flagged(name, tiny_ckpt):
    """Identical clouds show no motion (the issue's bad-input rule): zero flow, status
    "identical"; a different draw of the same scene still goes through the estimator."""
    pc1, pc2 = _clouds(3000, 3000)
    est = make_estimator(name, tiny_ckpt if name == "flownet3d" else None, n_points=512)
    assert (est.estimate(pc1, pc1.copy()) == 0).all() and est.last_status == "identical"
    est.estimate(pc1, pc2)
    assert est.last_status != "identical"


def test_flownet3d_fewer_points_than_sample_size(tiny_ckpt):
    pc1, pc2 = _clouds(40, 30)
    out = make_estimator("flownet3d", tiny_ckpt, n_points=256).estimate(pc1, pc2)
    assert out.shape == (40, 3) and np.isfinite(out).all()


def _propagate(src, flow, dst):
    needed, weights, nearest = _propagation(src, dst)
    return np.einsum("tk,tkc->tc", weights, flow[needed][nearest])


def test_propagation_exact_at_samples_and_idw_between():
    src = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]], np.float32)
    flow = np.arange(12, dtype=np.float32).reshape(4, 3)
    np.testing.assert_allclose(_propagate(src, flow, src), flow, atol=1e-5)
    mid = _propagate(src, flow, np.array([[1.0, 0, 0]], np.float32))
    # nearest three: p0 (d=1), p1 (d=1), then p2/p3 tie at sqrt(5): weights 1, 1, 1/sqrt5
    w = np.array([1, 1, 1 / np.sqrt(5)])
    third = flow[2] if np.allclose(mid, (w[:, None] * flow[[0, 1, 2]]).sum(0) / w.sum()) \
        else flow[3]
    np.testing.assert_allclose(mid[0], (w[:, None] * np.stack([flow[0], flow[1], third])).sum(0)
                               / w.sum(), atol=1e-5)


def test_missing_checkpoint_says_how_to_train(tmp_path):
    with pytest.raises(InputError, match="train-flow"):
        make_estimator("flownet3d", tmp_path / "none.pt")
    with pytest.raises(InputError, match="unknown flow estimator 'no-such'"):
        make_estimator("no-such")


def test_estimator_runs_on_model_directly():
    torch.manual_seed(0)
    est = FlowNet3DEstimator(FlowNet3D(model_config("tiny")), n_points=128)
    assert est.estimate(*_clouds(200, 200)).shape == (200, 3)


def test_flownet3d_runs_on_cuda_when_present():
    import torch

    from flowmot.errors import InputError
    from flowmot.flow.estimators import torch_device

    assert torch_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    est = make_estimator("flownet3d", n_points=256)
    assert est.device.type == torch_device("auto")
    assert next(est.model.parameters()).device.type == est.device.type
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA requested"):
            make_estimator("flownet3d", device="cuda")
