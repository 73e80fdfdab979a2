"""eval-flow's loop: a stateful estimator sees the root's pairs in order, uninterrupted."""

from __future__ import annotations

import numpy as np

from flowmot.flow.estimators import Estimator
from flowmot.flow.evaluate import evaluate_estimator


class _Recorder(Estimator):
    """Zero flow; remembers the size of every pc2 it is given."""

    cache_key = "recorder"

    def __init__(self):
        self.calls: list[int] = []

    def _estimate(self, pc1, pc2):
        self.calls.append(len(pc2))
        return np.zeros((len(pc1), 3), np.float32)


def test_the_identity_tests_come_after_every_pair(tiny_root):
    from flowmot.flow.data import load_pair, pair_files, prepare_pair

    est = _Recorder()
    out = evaluate_estimator(est, tiny_root, "val", progress=False)
    sizes = [len(prepare_pair(load_pair(f)).pc2) for f in pair_files(tiny_root, "val")]
    assert out["pairs"] == len(sizes) >= 2
    assert est.calls[:len(sizes)] == sizes  # the pairs first, in order, nothing between
    assert len(est.calls) > len(sizes)  # then the identity tests
    assert out["identity_mean"] == 0.0
