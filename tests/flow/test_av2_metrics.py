"""Argoverse 2 metrics: brute-force definitions and, where installed, bucketed-scene-flow-eval."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.flow.metrics import AV2_DYNAMIC, BUCKET_EDGES, Av2Metrics


def _data(seed=0, n=3000):
    rng = np.random.default_rng(seed)
    ego = np.tile(rng.normal(size=3) * [1.0, 0.1, 0.0], (n, 1))
    fg = rng.random(n) < 0.4
    comp = np.zeros((n, 3))  # ego-compensated truth: background static, objects some speed
    speeds = rng.choice([0.0, 0.01, 0.2, 0.7, 1.5], n)
    comp[fg] = rng.normal(size=(fg.sum(), 3)) * 0.1 + np.c_[speeds[fg], np.zeros((fg.sum(), 2))]
    pred_comp = comp + rng.normal(size=(n, 3)) * 0.05
    return ego + comp, ego + pred_comp, ego, fg, comp, pred_comp


def test_threeway_matches_brute_force_and_is_ego_invariant():
    gt, pred, ego, fg, comp, pred_comp = _data()
    m = Av2Metrics()
    m.add(pred, gt, ego, fg)
    out = m.as_dict()
    err = np.linalg.norm(pred - gt, axis=1)
    speed = np.linalg.norm(comp, axis=1)
    dyn = speed >= AV2_DYNAMIC
    ref = {"FD": err[fg & dyn].mean(), "FS": err[fg & ~dyn].mean(), "BS": err[~fg].mean()}
    for k, v in ref.items():
        assert out[f"EPE_{k}"] == pytest.approx(v, rel=1e-9)
    assert out["EPE_threeway"] == pytest.approx(np.mean(list(ref.values())), rel=1e-9)
    # the same errors without the ego flow: identical figures
    m2 = Av2Metrics()
    m2.add(pred_comp, comp, np.zeros_like(ego), fg)
    assert m2.as_dict()["EPE_threeway"] == pytest.approx(out["EPE_threeway"], rel=1e-9)


def test_bucketed_matches_brute_force():
    gt, pred, ego, fg, comp, _ = _data(1)
    m = Av2Metrics()
    m.add(pred[:1500], gt[:1500], ego[:1500], fg[:1500])  # pooling over two "pairs"
    m.add(pred[1500:], gt[1500:], ego[1500:], fg[1500:])
    out = m.as_dict()
    err = np.linalg.norm(pred - gt, axis=1)
    speed = np.linalg.norm(comp, axis=1)
    statics, dyns = [], []
    for cls in (~fg, fg):
        s = cls & (speed < BUCKET_EDGES[1])
        statics.append(err[s].mean())
        ratios = []
        for lo, hi in zip(BUCKET_EDGES[1:-1], BUCKET_EDGES[2:], strict=True):
            b = cls & (speed >= lo) & (speed < hi)
            if b.any():
                ratios.append(err[b].mean() / speed[b].mean())
        if ratios:
            dyns.append(np.mean(ratios))
    assert out["bucketed_static_EPE"] == pytest.approx(np.mean(statics), rel=1e-9)
    assert out["bucketed_dynamic_normalized"] == pytest.approx(np.mean(dyns), rel=1e-9)


def test_agrees_with_bucketed_scene_flow_eval():
    pytest.importorskip("bucketed_scene_flow_eval")
    try:
        from bucketed_scene_flow_eval.datastructures import PointCloud
        from bucketed_scene_flow_eval.eval.bucketed_epe import (
            BucketedEvalFrameResult,
            BucketResultMatrix,
        )
    except (ImportError, OSError) as e:  # its open3d needs system libraries
        pytest.skip(f"bucketed_scene_flow_eval does not import here ({e})")
    gt, pred, ego, fg, comp, pred_comp = _data(2)
    names = {0: "background", 1: "foreground"}
    buckets = list(zip(BUCKET_EDGES, BUCKET_EDGES[1:], strict=False))
    ids = fg.astype(np.int64)
    xyz = np.random.default_rng(3).uniform(-20, 20, (len(gt), 3))
    res = BucketedEvalFrameResult(PointCloud(xyz), ids, comp, pred_comp, class_id_to_name=names,
                                  distance_thresholds=[np.inf], max_speed_thresholds=buckets)
    matrix = BucketResultMatrix(sorted(names.values()), buckets)
    for key, val in res.class_error_dict.items():
        matrix.accumulate_value(key.name, key.speed_thresholds, val.avg_epe, val.avg_speed,
                                val.count)
    theirs = matrix.get_mean_average_values()
    m = Av2Metrics()
    m.add(pred, gt, ego, fg)
    ours = m.as_dict()
    assert ours["bucketed_static_EPE"] == pytest.approx(theirs.static_epe, rel=1e-6)
    assert ours["bucketed_dynamic_normalized"] == pytest.approx(theirs.dynamic_error, rel=1e-6)
    # three-way: their speed split (0, 0.05), (0.05, inf) per class
    three = BucketedEvalFrameResult(PointCloud(xyz), ids, comp, pred_comp, class_id_to_name=names,
                                    distance_thresholds=[np.inf],
                                    max_speed_thresholds=[(0, AV2_DYNAMIC), (AV2_DYNAMIC, np.inf)])
    split = {(k.name, k.speed_thresholds[0] > 0): v.avg_epe
             for k, v in three.class_error_dict.items()}
    assert ours["EPE_FD"] == pytest.approx(split[("foreground", True)], rel=1e-6)
    assert ours["EPE_FS"] == pytest.approx(split[("foreground", False)], rel=1e-6)
    bg = [v for (name, _), v in split.items() if name == "background"]
    assert ours["EPE_BS"] == pytest.approx(bg[0], rel=1e-6)  # background: all static here
