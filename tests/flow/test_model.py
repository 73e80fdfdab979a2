"""FlowNet3D model: parameter count, exact first-layer factorisation, permutation, gradients."""

from __future__ import annotations

import numpy as np
import torch

from flowmot.flow import ops
from flowmot.flow.model import FlowNet3D, FlowNet3DConfig, count_parameters, small_config
from flowmot.flow.train import model_config


def test_published_parameter_count():
    # FlowNet3D with RGB input (as on FlyingThings3D): 1,235,075 parameters
    assert count_parameters(FlowNet3D(FlowNet3DConfig(in_features=3))) == 1_235_075


def test_config_round_trip():
    cfg = small_config()
    assert FlowNet3DConfig.from_dict(cfg.to_dict()) == cfg


def _tiny_model(seed=0):
    torch.manual_seed(seed)
    return FlowNet3D(model_config("tiny")).eval()


def _naive_setconv(layer, xyz, feat):
    """Reference: build the concatenated (rel xyz, features) group, then the MLP."""
    s = layer.spec
    new_xyz = ops.gather_points(xyz, ops.farthest_point_sample(xyz, s.npoint))
    idx = ops.ball_query(new_xyz, xyz, s.radius, s.nsample)
    g = ops.group(xyz, idx) - new_xyz.unsqueeze(2)
    if feat is not None:
        g = torch.cat([g, ops.group(feat, idx)], -1)
    return new_xyz, layer.mlp(g).max(2).values


def test_factorised_first_layer_equals_concatenation():
    model = _tiny_model()
    xyz = torch.randn(2, 200, 3) * 3
    feat = torch.randn(2, 200, model.sa2.mlp.first_linear().in_features - 3)
    for layer, f in ((model.sa1, None), (model.sa2, feat)):
        a = layer(xyz, f)[1]
        b = _naive_setconv(layer, xyz, f)[1]
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
    # flow embedding: compare with the explicit [f2, f1, p2 - p1] concatenation
    fe = model.fe
    c = (fe.mlp.first_linear().in_features - 3) // 2
    x1, x2 = torch.randn(2, 30, 3), torch.randn(2, 40, 3)
    f1, f2 = torch.randn(2, 30, c), torch.randn(2, 40, c)
    _, idx = ops.knn(x1, x2, fe.nsample)
    cat = torch.cat([ops.group(f2, idx), f1.unsqueeze(2).expand(-1, -1, fe.nsample, -1),
                     ops.group(x2, idx) - x1.unsqueeze(2)], -1)
    torch.testing.assert_close(fe(x1, f1, x2, f2), fe.mlp(cat).max(2).values,
                               atol=1e-4, rtol=1e-4)


def test_output_shape_and_translation_invariance():
    model = _tiny_model()
    p1, p2 = torch.randn(1, 300, 3) * 5, torch.randn(1, 280, 3) * 5
    with torch.no_grad():
        f = model(p1, p2)
        g = model(p1 + 100.0, p2 + 100.0)  # frames are centred on frame 1's mean
    assert f.shape == (1, 300, 3)
    torch.testing.assert_close(f, g, atol=1e-3, rtol=1e-3)


def test_permutation_behaviour():
    """Documented: the model is permutation-equivariant in pc1 and invariant in pc2 as long
    as each cloud's first point (the FPS seed) stays first."""
    model = _tiny_model()
    rng = np.random.default_rng(0)
    p1, p2 = torch.randn(1, 300, 3) * 5, torch.randn(1, 300, 3) * 5
    perm1 = np.concatenate([[0], 1 + rng.permutation(299)])
    perm2 = np.concatenate([[0], 1 + rng.permutation(299)])
    with torch.no_grad():
        f = model(p1, p2)[0].numpy()
        g = model(p1[:, perm1], p2[:, perm2])[0].numpy()
    np.testing.assert_allclose(g, f[perm1], atol=1e-4)


def test_gradients_reach_every_parameter():
    model = FlowNet3D(model_config("tiny")).train()
    p1, p2 = torch.randn(2, 256, 3) * 5, torch.randn(2, 256, 3) * 5
    model(p1, p2).pow(2).mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert not missing
