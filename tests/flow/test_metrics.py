"""Metrics against hand-computed cases (strict comparisons, rel = err / |gt|)."""

from __future__ import annotations

import math

import numpy as np

from flowmot.flow.metrics import FlowMetrics, SplitMetrics, flow_metrics


def test_hand_computed_case():
    gt = np.array([[1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0], [0.5, 0, 0]])
    pred = gt + np.array([[0.04, 0, 0],   # err .04: strict, relaxed, not outlier
                          [0.0, 0.06, 0],  # err .06, rel .06: relaxed only
                          [0.2, 0, 0],     # gt 0 (rel inf), err .2: none, not outlier
                          [0.15, 0, 0],    # err .15, rel .075: relaxed (rel<.1), not outlier
                          [0.0, 0.4, 0]])  # err .4, rel .8: outlier
    m = flow_metrics(pred, gt)
    assert math.isclose(m["EPE3D"], (0.04 + 0.06 + 0.2 + 0.15 + 0.4) / 5)
    assert m["Acc3DS"] == 1 / 5
    assert m["Acc3DR"] == 3 / 5
    assert m["Outliers"] == 2 / 5  # the zero-gt point has rel = inf > 10%: an outlier
    assert m["points"] == 5


def test_strict_thresholds():
    # errors exactly on the thresholds (err and rel are exact in float64 here)
    gt = np.array([[1.0, 0, 0], [1.0, 0, 0], [10.0, 0, 0]])
    pred = gt + np.array([[0, 0.05, 0], [0, 0.1, 0], [0, 0.3, 0]])
    m = flow_metrics(pred, gt)
    # 1st: err = rel = .05: not strict (<), relaxed. 2nd: err = rel = .1: not relaxed,
    # not an outlier (> is strict). 3rd: err .3 (not > .3), rel .03: strict via rel.
    assert m["Acc3DS"] == 1 / 3
    assert m["Acc3DR"] == 2 / 3
    assert m["Outliers"] == 0.0


def test_pooled_over_points_and_split():
    acc = SplitMetrics()
    gt = np.zeros((4, 3))
    pred = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    acc.add(pred, gt, np.array([True, False, False, False]))
    acc.add(np.zeros((1, 3)), np.zeros((1, 3)), np.array([False]))
    d = acc.as_dict()
    assert d["all"]["EPE3D"] == 1 / 5  # pooled: 5 points
    assert d["moving"]["EPE3D"] == 1.0 and d["moving"]["points"] == 1
    assert d["static"]["EPE3D"] == 0.0 and d["static"]["Acc3DS"] == 1.0


def test_empty_is_nan():
    m = FlowMetrics().as_dict()
    assert math.isnan(m["EPE3D"]) and m["points"] == 0
