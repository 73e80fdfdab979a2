"""The training-free ``icp`` estimator: analytic scenes, registration, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowmot.errors import FlowMOTWarning
from flowmot.flow.base import MIN_POINTS
from flowmot.flow.estimators import make_estimator
from flowmot.flow.icp import (
    IcpFlowEstimator,
    IcpSettings,
    cloud_columns,
    dbscan_labels,
    ego_pose,
    near_cells,
    register_pair,
    unexplained,
    usable_clusters,
    voxel_labels,
)
from flowmot.flow.neighbours import Columns

pytest.importorskip("kiss_icp")
pytest.importorskip("sklearn")


def _pose(yaw_deg: float, tx: float, ty: float) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:2, 3] = tx, ty
    return pose


def _world(rng: np.random.Generator, n: int = 16000) -> np.ndarray:
    """Random samples of a static street: two facades with recesses, poles, parked boxes."""
    parts = []
    for side in (-1, 1):  # facades at y = +-9 m with 1 m recesses every 6 m (texture in x)
        x = rng.uniform(-10, 50, n // 4)
        y = side * (9 + (np.floor(x / 6) % 2))
        parts.append(np.c_[x, y, rng.uniform(0.2, 4, len(x))])
    for px in np.arange(0, 50, 7.0):  # poles, r = 0.15 m
        a = rng.uniform(0, 2 * np.pi, 200)
        parts.append(np.c_[px + 0.15 * np.cos(a), 6 + 0.15 * np.sin(a), rng.uniform(0.2, 3, 200)])
    return np.concatenate(parts)


def _box(rng: np.random.Generator, centre, n: int = 1200) -> np.ndarray:
    """Samples of a 4 x 1.8 x 1.5 m box's faces."""
    u = rng.uniform(-1, 1, (n, 3)) * [2.0, 0.9, 0.75]
    face = rng.integers(0, 3, n)
    u[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * np.array([2.0, 0.9, 0.75])[face]
    return u + np.asarray(centre) + [0, 0, 0.75]


def _scene(ego: np.ndarray, box_motion, seed: int = 0):
    """(pc1, pc2, true flow, box mask): independent samplings of the surfaces per frame."""
    rng = np.random.default_rng(seed)
    w1, w2 = _world(rng), _world(rng)
    b1 = _box(rng, [15, 2, 0])
    b2 = _box(rng, np.array([15, 2, 0]) + box_motion)
    pc1 = np.concatenate([w1, b1]).astype(np.float32)
    world2 = np.concatenate([w2, b2])
    pc2 = (world2 @ ego[:3, :3].T + ego[:3, 3]).astype(np.float32)
    moved = np.concatenate([w1, b1 + box_motion])
    flow = (moved @ ego[:3, :3].T + ego[:3, 3] - pc1).astype(np.float32)
    box = np.r_[np.zeros(len(w1), bool), np.ones(len(b1), bool)]
    return pc1, pc2, flow, box


@pytest.mark.parametrize("yaw, tx, ty", [(0.0, -0.2, 0.0), (2.0, -1.5, 0.1), (-3.0, -2.5, -0.2)])
def test_register_pair_recovers_the_ego_pose(yaw, tx, ty):
    ego = _pose(yaw, tx, ty)
    pc1, pc2, _, _ = _scene(ego, np.zeros(3))
    got = register_pair(pc1, pc2, planar=True)
    np.testing.assert_allclose(got[:3, 3], ego[:3, 3], atol=0.05)
    assert abs(np.degrees(np.arctan2(got[1, 0], got[0, 0])) - yaw) < 0.2


def test_static_scene_gets_the_ego_flow_and_a_moving_box_its_own():
    ego = _pose(1.0, -1.0, 0.0)
    pc1, pc2, flow, box = _scene(ego, np.array([2.0, 0.3, 0.0]))
    est = IcpFlowEstimator()
    pred = est.estimate(pc1, pc2)
    err = np.linalg.norm(pred - flow, axis=1)
    assert est.last_status == "ok" and est.last_moving_clusters >= 1
    assert np.median(err[~box]) < 0.05
    assert np.median(err[box]) < 0.15
    # nearest neighbour cannot do this: the box moved 2 m
    nn = make_estimator("nn").estimate(pc1, pc2)
    assert np.median(np.linalg.norm(nn - flow, axis=1)[box]) > 0.5


def test_identity_and_resampled_identity_give_zero_flow():
    pc1, _, _, _ = _scene(np.eye(4), np.zeros(3))
    est = make_estimator("icp")
    same = est.estimate(pc1, pc1.copy())
    assert est.last_status == "identical" and (same == 0).all()
    other = _scene(np.eye(4), np.zeros(3), seed=1)[1]  # the same static street, resampled
    flow = est.estimate(pc1, other)
    assert np.linalg.norm(flow, axis=1).mean() < 0.03


def test_bad_input_gives_defined_flagged_results():
    est = IcpFlowEstimator()
    few = np.random.default_rng(0).normal(size=(MIN_POINTS - 1, 3)).astype(np.float32)
    pc1, pc2, _, _ = _scene(_pose(0, -1, 0), np.zeros(3))
    with pytest.warns(FlowMOTWarning, match="fewer than"):
        out = est.estimate(few, pc2)
    assert out.shape == few.shape and (out == 0).all() and est.last_status == "too-few-points"
    assert est.estimate(np.zeros((0, 3)), pc2).shape == (0, 3)
    # NaN rows: dropped by the base class with a warning, the rest still estimated
    bad = pc1.copy()
    bad[:5] = np.nan
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = est.estimate(bad, pc2)
    assert any("NaN/inf" in str(w.message) for w in caught)
    assert np.isfinite(out).all() and (out[:5] == 0).all()
    # Registration that cannot converge (two unrelated point blobs): identity, flagged.
    rng = np.random.default_rng(3)
    a = rng.normal(size=(500, 3)).astype(np.float32)
    b = (rng.normal(size=(500, 3)) + [40.0, 40.0, 0.0]).astype(np.float32)
    pose, ok = ego_pose(a, b)
    assert not ok and (pose == np.eye(4)).all()
    with pytest.warns(RuntimeWarning, match="did not converge"):
        out = est.estimate(a, b)
    assert est.last_status == "registration-failed" and np.isfinite(out).all()


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 250), eps=st.floats(0.2, 1.0), min_samples=st.integers(1, 10),
       seed=st.integers(0, 2**16))
def test_dbscan_labels_equal_scikit_learn(n, eps, min_samples, seed):
    from sklearn.cluster import DBSCAN

    # on a coarse lattice, so that points sit at exactly eps from each other too
    points = np.random.default_rng(seed).integers(0, 12, (n, 3)) * 0.25
    want = DBSCAN(eps=eps, min_samples=min_samples).fit_predict(points) if n else []
    np.testing.assert_array_equal(dbscan_labels(points, eps, min_samples), want)


@settings(max_examples=15, deadline=None)
@given(n=st.integers(200, 700), eps=st.floats(0.2, 0.8), min_samples=st.integers(1, 40),
       seed=st.integers(0, 2**16))
def test_dbscan_labels_equal_scikit_learn_on_crowded_points(n, eps, min_samples, seed):
    """Many points on few lattice sites (repeated points, tens of neighbours each): more
    pairs within eps than the pair list first holds, border points between clusters."""
    from sklearn.cluster import DBSCAN

    points = np.random.default_rng(seed).integers(0, 5, (n, 3)) * 0.25
    want = DBSCAN(eps=eps, min_samples=min_samples).fit_predict(points)
    np.testing.assert_array_equal(dbscan_labels(points, eps, min_samples), want)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(0, 400), voxel=st.floats(0.05, 3.0), scale=st.floats(0.1, 2000.0),
       seed=st.integers(0, 2**16))
def test_voxel_labels_equal_numpy_unique(n, voxel, scale, seed):
    """The radix-sorted voxels are ``np.unique``'s of the (x, y, z) cells: the same
    voxels in the same order, each represented by its first point."""
    points = np.random.default_rng(seed).normal(size=(n, 3)) * scale
    first, inverse = voxel_labels(points, voxel)
    if n == 0:
        assert len(first) == len(inverse) == 0
        return
    cells = np.floor(points / voxel).astype(np.int64)
    _, want_first, want_inverse = np.unique(cells, axis=0, return_index=True,
                                            return_inverse=True)
    np.testing.assert_array_equal(first, want_first)
    np.testing.assert_array_equal(inverse, want_inverse.reshape(-1))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), n_rows=st.integers(0, 30), extent=st.floats(1.0, 8.0))
def test_usable_clusters_are_scikit_learn_clusters_filtered_by_size_extent_and_query(
        seed, n_rows, extent):
    """Each usable cluster is a DBSCAN cluster (scikit-learn's, on the voxel
    representatives, spread back) of at least 3 points, within the extent, and with a
    query holding a queried row; with a query only nearby points are clustered, which
    changes no cluster holding one."""
    from sklearn.cluster import DBSCAN

    rng = np.random.default_rng(seed)
    blobs = [rng.normal(size=(rng.integers(1, 60), 3)) * rng.uniform(0.1, 3.0)
             + [*rng.uniform(-30, 30, 2), 0.0] for _ in range(12)]
    warped = np.concatenate(blobs)
    s = IcpSettings(max_cluster_extent=extent)
    reps, vox_of = voxel_labels(warped, s.cluster_voxel)
    labels = DBSCAN(eps=s.cluster_eps, min_samples=s.cluster_min_points).fit_predict(
        warped[reps])[vox_of]
    rows = None if n_rows == 0 else rng.choice(len(warped), n_rows, replace=False)
    want = []
    for c in range(labels.max() + 1):
        members = np.flatnonzero(labels == c)
        if len(members) < 3 or np.ptp(warped[members, :2], axis=0).max() > extent:
            continue
        if rows is not None and not np.isin(members, rows).any():
            continue
        want.append(members)
    got, found = usable_clusters(warped, np.arange(len(warped)), s, rows)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    if rows is None:
        assert found == labels.max() + 1


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), radius=st.floats(0.05, 1.5), yaw=st.floats(-0.3, 0.3))
def test_unexplained_equals_the_k_d_tree_test(seed, radius, yaw):
    """The fresh test asked of pc1's columns: pc2 points with no k-d tree neighbour of
    pc1 within ``radius`` once moved back by the ego pose."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    pc1 = rng.uniform(-8, 8, (500, 3))
    ego = _pose(np.degrees(yaw), -1.0, 0.3)
    pc2 = np.concatenate([pc1[:300] @ ego[:3, :3].T + ego[:3, 3]
                          + rng.normal(0, radius, (300, 3)), rng.uniform(-8, 8, (200, 3))])
    back = np.linalg.inv(ego)
    d, _ = cKDTree(pc1).query(pc2 @ back[:3, :3].T + back[:3, 3], k=1,
                              distance_upper_bound=radius)
    np.testing.assert_array_equal(unexplained(pc2, ego, cloud_columns(pc1), radius),
                                  ~np.isfinite(d))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), reach=st.floats(0.5, 25.0), n_query=st.integers(0, 20))
def test_near_cells_against_brute_force(seed, reach, n_query):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-50, 50, (300, 2))
    query = points[rng.choice(300, n_query)]
    held = {tuple(c) for c in np.floor(query / reach).astype(np.int64)}
    want = [any((c[0] + i, c[1] + j) in held for i in (-1, 0, 1) for j in (-1, 0, 1))
            for c in np.floor(points / reach).astype(np.int64)]
    np.testing.assert_array_equal(near_cells(points, query, reach), want)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), clip=st.floats(0.1, 2.0), sizes=st.lists(
    st.integers(1, 40), min_size=1, max_size=5))
def test_clipped_distances_from_columns_equal_brute_force(seed, clip, sizes):
    """The clusters' static fits asked of pc2's columns: each subset's mean distance to its
    nearest cloud point, clipped, as a brute-force search gives it (and the k-d tree)."""
    from scipy.spatial import cKDTree

    from flowmot.flow.icp import _clipped_distances, cloud_columns

    rng = np.random.default_rng(seed)
    cloud = rng.uniform(-5, 5, (400, 3))
    subsets = [rng.uniform(-6, 6, (k, 3)) for k in sizes]
    want = [float(np.minimum(np.sqrt(((sub[:, None] - cloud[None]) ** 2).sum(-1)).min(1),
                             clip).mean()) for sub in subsets]
    tree = cKDTree(cloud)
    got = _clipped_distances(subsets, cloud_columns(cloud), clip)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got == [float(np.minimum(tree.query(sub, k=1, distance_upper_bound=clip)[0],
                                    clip).mean()) for sub in subsets]


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 300), n_query=st.integers(0, 200), radius=st.floats(0.05, 3.0),
       spread=st.floats(0.5, 40.0), seed=st.integers(0, 2**16))
def test_columns_any_within_equals_brute_force(n, n_query, radius, spread, seed):
    rng = np.random.default_rng(seed)
    cloud = rng.normal(0, spread, (n, 3))
    queries = np.r_[rng.normal(0, spread, (n_query, 3)),
                    cloud[: n_query // 4] + rng.normal(0, radius, (min(n, n_query // 4), 3))]
    d2 = ((queries[:, None] - cloud[None]) ** 2).sum(-1)
    want = (d2 < radius ** 2).any(1) if n else np.zeros(len(queries), bool)
    np.testing.assert_array_equal(Columns(cloud, radius).any_within(queries, radius), want)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 300), n_query=st.integers(0, 200), radius=st.floats(0.05, 3.0),
       width=st.floats(0.1, 2.0), lattice=st.booleans(), seed=st.integers(0, 2**16))
def test_columns_nearest_equals_the_kd_tree(n, n_query, radius, width, lattice, seed):
    """The nearest point within a radius from :class:`Columns` is the k-d tree's (the
    same distances, bit for bit, and indices), with or without hints, right or wrong,
    and for radii wider than the columns; on a lattice, points tie at the radius too."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    if lattice:
        cloud = rng.integers(0, 8, (n, 3)) * 0.25
        queries = rng.integers(0, 8, (n_query, 3)) * 0.25
        cloud = np.unique(cloud, axis=0)  # no exact duplicates: equidistant ties by index
    else:
        cloud = rng.normal(0, 5.0, (n, 3))
        queries = np.r_[rng.normal(0, 5.0, (n_query, 3)),
                        cloud[: n_query // 2] + rng.normal(0, radius, (min(n, n_query // 2), 3))]
    columns = Columns(cloud, width)
    if len(cloud) == 0:
        d, j = columns.nearest(queries, radius)
        assert np.isinf(d).all() and (j == 0).all()
        return
    want_d, want_j = cKDTree(cloud).query(queries, k=1, distance_upper_bound=radius)
    right = np.where(np.isfinite(want_d), want_j, -1)
    for hint in (None, right, rng.integers(-1, len(cloud) + 1, len(queries))):
        d, j = columns.nearest(queries, radius, hint)
        np.testing.assert_array_equal(d, want_d)
        if not lattice:  # equidistant points (lattice): the tree's pick is its own
            np.testing.assert_array_equal(j, want_j)
        else:
            found = np.isfinite(d)
            np.testing.assert_array_equal(np.linalg.norm(cloud[j[found]] - queries[found], axis=1),
                                          d[found])
    np.testing.assert_array_equal(columns.any_within(queries, radius), np.isfinite(want_d))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 200), n_query=st.integers(1, 60), radius=st.floats(0.1, 2.0),
       width=st.floats(0.1, 1.5), k=st.sampled_from([1, 4, 12]), seed=st.integers(0, 2**16))
def test_columns_break_ties_by_the_lowest_index(n, n_query, radius, width, k, seed):
    """On a lattice with repeated points many points are exactly as near: the nearest
    within a radius and the k nearest are the least squared distances, then the lowest
    indices (brute force), whichever way the columns are scanned."""
    rng = np.random.default_rng(seed)
    cloud = rng.integers(0, 6, (n, 3)) * 0.25
    queries = rng.integers(-1, 7, (n_query, 3)) * 0.25
    d2 = ((cloud[None] - queries[:, None]) ** 2).sum(-1)  # exact on the lattice
    ranked = np.lexsort((np.broadcast_to(np.arange(n), d2.shape), d2), axis=1)
    columns = Columns(cloud, width)
    d, j = columns.nearest(queries, radius)
    first = ranked[:, 0]
    inside = d2[np.arange(n_query), first] < radius ** 2
    np.testing.assert_array_equal(j, np.where(inside, first, n))
    np.testing.assert_array_equal(d[inside], np.sqrt(d2[np.arange(n_query), first])[inside])
    kd, kj = columns.knn(queries, k)
    kd, kj = kd.reshape(n_query, -1), kj.reshape(n_query, -1)
    want = ranked[:, :k]
    np.testing.assert_array_equal(kj[:, :want.shape[1]], want)
    np.testing.assert_array_equal(kd[:, :want.shape[1]],
                                  np.sqrt(np.take_along_axis(d2, want, 1)))
    # within the radius: the same ranking, cut where the squared distance reaches it
    kd, kj = columns.knn(queries, k, radius)
    kd, kj = kd.reshape(n_query, -1), kj.reshape(n_query, -1)
    within = np.take_along_axis(d2, want, 1) < radius ** 2
    np.testing.assert_array_equal(kj[:, :want.shape[1]], np.where(within, want, n))


def test_cache_key_names_the_settings():
    assert IcpFlowEstimator().cache_key.startswith("icp-")
    assert IcpFlowEstimator().cache_key != IcpFlowEstimator(remove_ground=True).cache_key


def test_ego_compensated_flownet3d_adds_the_registered_ego_flow():
    """A network that predicts zero residual gives exactly the registered ego flow; the
    identity test then gives ~0 whatever the network learned about ego speeds."""
    import torch

    from flowmot.flow.estimators import FlowNet3DEstimator
    from flowmot.flow.model import FlowNet3D
    from flowmot.flow.train import model_config

    torch.manual_seed(0)
    model = FlowNet3D(model_config("tiny"))
    with torch.no_grad():
        model.out.weight.zero_()
        model.out.bias.zero_()
    ego = _pose(1.0, -1.2, 0.05)
    pc1, pc2, flow, box = _scene(ego, np.zeros(3))
    est = FlowNet3DEstimator(model, n_points=512, ego_compensation=True)
    assert est.cache_key.endswith("-eco2")
    pred = est.estimate(pc1, pc2)
    assert est.last_status == "ok"
    assert np.median(np.linalg.norm(pred - flow, axis=1)) < 0.05
    same = est.estimate(pc1, pc1.copy())
    assert np.linalg.norm(same, axis=1).mean() < 0.01
    plain = FlowNet3DEstimator(model, n_points=512)
    assert np.abs(plain.estimate(pc1, pc2)).max() < 1e-6  # no compensation: the zero output


def test_shipped_ego_checkpoint_switches_compensation_on():
    from flowmot.flow.checkpoint import SHIPPED, UNCOMPENSATED

    assert SHIPPED.name == "flownet3d_ego.pt"
    assert make_estimator("flownet3d").cache_key.endswith("-eco2")  # the default
    assert "-eco" not in make_estimator("flownet3d", UNCOMPENSATED).cache_key


def test_clusters_fitted_together_get_the_fits_they_get_alone():
    # Two boxes moved by different motions, their subsets of different sizes and start
    # counts: fitted in one batch, each gets the pose it gets when fitted alone.
    rng = np.random.default_rng(4)
    b1, b2 = _box(rng, [10, 2, 0], 300), _box(rng, [25, -3, 0], 300)
    pc2 = np.concatenate([_world(rng), b1 + [1.5, 0.2, 0.0], b2 + [-0.8, 0.0, 0.0]])
    subs = [b1[:128], b2[:77], b1[128:131]]
    starts = [np.array([[1.4, 0.2, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]),
              np.array([[-0.6, 0.1, 0.0]]), np.array([[1.5, 0.2, 0.0], [0.2, 0.0, 0.0]])]
    est = IcpFlowEstimator()
    together = est._best_fits(subs, starts, pc2)
    for sub, start, (rot, trans, score) in zip(subs, starts, together, strict=True):
        alone_rot, alone_trans, alone_score = est._best_fits([sub], [start], pc2)[0]
        np.testing.assert_allclose(rot, alone_rot, atol=1e-12)
        np.testing.assert_allclose(trans, alone_trans, atol=1e-12)
        assert score == pytest.approx(alone_score, abs=1e-12)
    # and the fits are the motions: the first box's 1.5 m, the second's -0.8 m
    np.testing.assert_allclose(together[0][1][:2], [1.5, 0.2], atol=0.05)
    np.testing.assert_allclose(together[1][1][:2], [-0.8, 0.0], atol=0.05)
    # each score is the mean clipped distance at the fit's pose (a k-d tree's), also for
    # starts that stopped early, whose scores reuse their last match distances
    from scipy.spatial import cKDTree

    tree = cKDTree(pc2)
    for sub, (rot, trans, score) in zip(subs, together, strict=True):
        d, _ = tree.query(sub @ rot.T + trans, k=1, distance_upper_bound=est.settings.truncate)
        assert score == pytest.approx(np.minimum(d, est.settings.truncate).mean(), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 300), n_query=st.integers(0, 100), k=st.sampled_from([1, 3, 10]),
       width=st.floats(0.1, 2.0), far=st.booleans(), seed=st.integers(0, 2**16))
def test_columns_knn_equals_the_kd_tree(n, n_query, k, width, far, seed):
    """The k nearest points from :class:`Columns` (no radius) are the k-d tree's, nearest
    first: the same distances, bit for bit, and indices; for queries inside the cloud and
    far off its grid, and for k above the cloud's size (inf and n past it)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    cloud = rng.normal(0, 5.0, (n, 3))
    queries = rng.normal(0, 5.0, (n_query, 3)) + (rng.uniform(-80, 80, 3) if far else 0.0)
    want_d, want_j = cKDTree(cloud).query(queries, k=k)
    d, j = Columns(cloud, width).knn(queries, k)
    np.testing.assert_array_equal(d, want_d)
    np.testing.assert_array_equal(j, want_j)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 300), n_query=st.integers(0, 100), k=st.sampled_from([1, 3, 10]),
       width=st.floats(0.1, 2.0), radius=st.floats(0.05, 8.0), seed=st.integers(0, 2**16))
def test_columns_knn_within_a_radius_equals_the_kd_tree(n, n_query, k, width, radius, seed):
    """The k nearest points closer than a radius are the k-d tree's with that
    ``distance_upper_bound``: the same distances, bit for bit, and indices, inf and n in
    the slots left empty."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    cloud = rng.normal(0, 5.0, (n, 3))
    queries = rng.normal(0, 5.0, (n_query, 3))
    want_d, want_j = cKDTree(cloud).query(queries, k=k, distance_upper_bound=radius)
    d, j = Columns(cloud, width).knn(queries, k, radius)
    np.testing.assert_array_equal(d, want_d)
    np.testing.assert_array_equal(j, want_j)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(1, 400), high=st.integers(1, 2000),
       peaks=st.integers(1, 5))
def test_top_bins_are_argsorts_where_they_are_unique(seed, n, high, peaks):
    """The histogram's best bins without a sort: ``np.argsort``'s, where its ranking of
    them does not hang on equal counts (and flagged where it does)."""
    from flowmot.flow.icp import _top_bins

    hist = np.random.default_rng(seed).integers(0, high, n)
    unique, top = _top_bins(hist, peaks)
    want = np.argsort(hist)[::-1][:peaks]
    want = want[hist[want] > 0]
    values = np.sort(hist)[::-1][:peaks + 1]
    nonzero = values[:peaks][values[:peaks] > 0]
    ties = len(np.unique(nonzero)) < len(nonzero) or (
        len(nonzero) == peaks and len(values) > peaks and values[peaks - 1] == values[peaks])
    assert unique == (not ties)
    if unique:
        np.testing.assert_array_equal(top, want)
