"""Pair files, preprocessing, moving labels, dataset sampling; synthetic generator."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flowmot.errors import InputError
from flowmot.flow.data import (
    FlowPairDataset,
    load_pair,
    moving_mask,
    pair_files,
    prepare_pair,
    sample_indices,
    split_sequences,
)
from flowmot.flow.synthetic import generate_sequence
from tests.flow.conftest import TINY_SENSOR


def test_layout_and_splits(tiny_root):
    assert split_sequences(tiny_root, "train") == ["0000", "0001"]
    assert split_sequences(tiny_root, "val") == ["0002"]
    assert len(pair_files(tiny_root, "all")) == 6
    pair = load_pair(pair_files(tiny_root, "val")[0])
    assert pair.pos1.dtype == np.float32 and pair.flow.shape == pair.pos1.shape
    assert pair.ground1.dtype == bool and pair.instance1.dtype == np.int32


def test_synthetic_is_deterministic_and_rigid():
    a = generate_sequence(TINY_SENSOR, 2, seed=3)[0]
    b = generate_sequence(TINY_SENSOR, 2, seed=3)[0]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    # every instance moves rigidly: pairwise distances are preserved by the flow
    inst = a["instance1"]
    for i in np.unique(inst[inst >= 0])[:3]:
        p = a["pos1"][inst == i][:50].astype(np.float64)
        q = p + a["flow"][inst == i][:50]
        dp = np.linalg.norm(p[:, None] - p[None], axis=-1)
        dq = np.linalg.norm(q[:, None] - q[None], axis=-1)
        np.testing.assert_allclose(dp, dq, atol=1e-3)


def test_moving_mask_recovers_instances():
    pair = generate_sequence(TINY_SENSOR, 2, seed=4)[0]
    moving = moving_mask(pair["pos1"], pair["flow"], pair["ground1"])
    static_bg = (pair["instance1"] < 0)
    assert not moving[static_bg].any()  # background and ground follow the ego motion
    assert moving.any()


def test_prepare_pair_drops_ground_and_crops(tiny_root):
    pair = load_pair(pair_files(tiny_root, "val")[0])
    item = prepare_pair(pair)
    assert len(item.pc1) < len(pair.pos1)
    az = np.degrees(np.arctan2(item.pc1[:, 1], item.pc1[:, 0]))
    assert np.abs(az).max() <= 41.2 + 10.0 + 1e-6
    assert item.moving is not None and item.moving.shape == (len(item.pc1),)


def test_missing_key_names_file_and_key(tmp_path):
    bad = tmp_path / "000000.npz"
    np.savez(bad, pos1=np.zeros((3, 3), np.float32), pos2=np.zeros((3, 3), np.float32))
    with pytest.raises(InputError, match=r"000000\.npz: missing key 'flow'"):
        load_pair(bad)
    junk = tmp_path / "000001.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"000001\.npz"):
        load_pair(junk)
    shape = tmp_path / "000002.npz"
    np.savez(shape, pos1=np.zeros((3, 3)), pos2=np.zeros((3, 3)), flow=np.zeros((2, 3)))
    with pytest.raises(InputError, match="'flow' has shape"):
        load_pair(shape)


def test_sample_indices_small_and_large():
    rng = np.random.default_rng(0)
    i = sample_indices(10, 4, rng)
    assert len(set(i.tolist())) == 4
    j = sample_indices(3, 8, rng)
    assert len(j) == 8 and set(j.tolist()) == {0, 1, 2}


def test_dataset_reproducible_and_augmentation_keeps_rigidity(tiny_root):
    ds = FlowPairDataset(pair_files(tiny_root, "train"), n_points=256, augment=True, seed=1)
    a, b = ds[0], FlowPairDataset(ds.files, 256, augment=True, seed=1)[0]
    for x, y in zip(a, b, strict=True):
        assert (x == y).all()
    ds.set_epoch(1)
    assert not (ds[0][0] == a[0]).all()  # another epoch: another sample
    p, _, f, w = ds[0]
    assert p.shape == (256, 3) and f.shape == (256, 3) and w.shape == (256,)


def test_ego_yaw_augmentation_turns_frame_two_and_its_truth_together(tiny_root):
    """Frame 1 is untouched; frame 2 and pos1 + flow turn by one rotation about z, <= limit."""
    files = pair_files(tiny_root, "train")
    plain = FlowPairDataset(files, n_points=256, augment=True, seed=3)
    turned = FlowPairDataset(files, n_points=256, augment=True, seed=3, ego_yaw_deg=20.0)
    angles = []
    for i in range(len(files)):
        for epoch in range(4):
            plain.set_epoch(epoch)
            turned.set_epoch(epoch)
            (p1, p2, f, _), (q1, q2, g, _) = plain[i], turned[i]
            assert torch.equal(p1, q1)
            a, b = p2.double().numpy(), q2.double().numpy()
            angle = np.arctan2(
                (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a[:, :2] * b[:, :2]).sum()
            )
            c, s = np.cos(angle), np.sin(angle)
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            np.testing.assert_allclose(b, a @ rot.T, atol=1e-3)
            warped = (p1 + f).double().numpy() @ rot.T
            np.testing.assert_allclose((q1 + g).double().numpy(), warped, atol=1e-3)
            angles.append(abs(np.degrees(angle)))
    angles = np.array(angles)
    assert angles.max() <= 20.0 + 1e-6
    assert (angles < 1e-6).any() and (angles > 1.0).any()  # about half the pairs turn


def test_synthetic_flow_lands_on_the_next_scan():
    """The flow convention check: pos1 + flow lies on frame 2's surfaces (most points)."""
    from scipy.spatial import cKDTree
    pair = generate_sequence(TINY_SENSOR, 2, seed=6)[0]
    keep = ~pair["ground1"]
    tree = cKDTree(pair["pos2"])
    d_warped, _ = tree.query(pair["pos1"][keep] + pair["flow"][keep])
    d_wrong, _ = tree.query(pair["pos1"][keep] - pair["flow"][keep])  # opposite convention
    assert np.median(d_warped) < 0.5 * np.median(d_wrong)
    assert np.median(d_warped) < 0.25


def test_ego_compensation_is_exact_and_leaves_static_residuals_near_zero(tiny_root):
    """pc1 moved by the true ego pose, the truth the residual: the points land where they did."""
    from flowmot.flow.data import true_ego_pose

    files = pair_files(tiny_root, "train")
    plain = FlowPairDataset(files, n_points=256, seed=1)
    comp = FlowPairDataset(files, n_points=256, seed=1, ego_compensation=True)
    for i in range(len(files)):
        (p1, _, f, w), (q1, _, g, _) = plain[i], comp[i]
        np.testing.assert_allclose((q1 + g).numpy(), (p1 + f).numpy(), atol=1e-4)
        pose = true_ego_pose(load_pair(files[i]))
        np.testing.assert_allclose(q1.numpy(), p1.numpy() @ pose[:3, :3].T + pose[:3, 3],
                                   atol=1e-4)
        static = (w == 1).numpy()  # moving_weight 1: use the moving labels instead
        moving = comp.prepared(i).moving
        if moving is not None:
            res = np.linalg.norm(comp.prepared(i).flow[~moving], axis=1)
            assert res.max() <= 0.1 + 1e-6  # the definition of "static"
        assert static.all()


def test_identity_pairs_and_noise_augmentations_keep_the_truth_exact(tiny_root):
    files = pair_files(tiny_root, "train")
    ident = FlowPairDataset(files, n_points=256, augment=True, seed=2, identity_prob=1.0,
                            yaw_deg=0.0)
    for i in range(len(files)):
        p1, p2, f, _ = ident[i]
        assert torch.count_nonzero(f) == 0  # a scan against itself: flow 0
        src = ident.prepared(i).pc2
        # every pc1 point is a point of the scan (rotation 0, possibly mirrored in y)
        pts = {tuple(np.round(r, 4)) for r in np.abs(src)}
        assert all(tuple(np.round(r, 4)) in pts for r in np.abs(p1.numpy()[:20]))
    noisy = FlowPairDataset(files, n_points=256, augment=True, seed=2, ego_compensation=True,
                            ego_noise_m=0.05, ego_noise_deg=0.5, range_noise_m=0.05,
                            beam_dropout=0.3, yaw_deg=0.0)
    exact = FlowPairDataset(files, n_points=256, seed=2, ego_compensation=True)
    for i in range(len(files)):
        q1, _, g, _ = noisy[i]
        item = exact.prepared(i)
        # pc1 + truth still lands on a true destination of the scan (mirror aside)
        dest = {tuple(np.round(np.abs(r), 3)) for r in item.pc1 + item.flow}
        got = np.abs((q1 + g).numpy())
        assert np.mean([tuple(np.round(r, 3)) in dest for r in got]) > 0.95
