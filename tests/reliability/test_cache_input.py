"""A scene-flow cache entry holding NaN flow is a miss that names its file, not a hit."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.cache import FlowCache, cloud_digest
from flowmot.errors import FlowMOTWarning


class _Shift:
    """An estimator answering a known flow (one metre along x), counting its calls."""

    cache_key = "shift-test"

    def __init__(self) -> None:
        self.calls = 0

    def estimate(self, pc1, pc2):
        self.calls += 1
        return np.tile(np.float32([1.0, 0.0, 0.0]), (len(pc1), 1))


@pytest.mark.parametrize("poison", ["all", "one"])
def test_a_nan_entry_is_recomputed_and_named(tmp_path, poison):
    pc1 = np.random.default_rng(0).normal(size=(50, 3))
    pc2 = pc1 + [1.0, 0.0, 0.0]
    cache = FlowCache(tmp_path / "cache")
    flow = np.zeros((50, 3), np.float32)
    flow[:] = np.nan if poison == "all" else 0.0
    flow[7] = np.nan
    cache.store("shift-test", "0000", 0, 1, cloud_digest(pc1, pc2), flow)
    entry = cache.path("shift-test", "0000", 0, 1)
    estimator = _Shift()
    with pytest.warns(FlowMOTWarning, match=str(entry)):
        got = cache.flow(estimator, "0000", 0, 1, pc1, pc2)
    assert estimator.calls == 1 and cache.stats.misses == 1 and cache.stats.hits == 0
    np.testing.assert_array_equal(got, np.tile([1.0, 0.0, 0.0], (50, 1)))
    # the recomputed flow replaced the entry: the next read is a clean hit
    again = cache.flow(estimator, "0000", 0, 1, pc1, pc2)
    assert estimator.calls == 1 and cache.stats.hits == 1
    np.testing.assert_array_equal(again, got)
