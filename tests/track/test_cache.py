"""The on-disk scene-flow cache: hits, stale entries, atomic writes, corrupt files."""

import numpy as np

from flowmot.cache import FlowCache


class Counting:
    cache_key = "count/v1 ckpt=abc"  # characters a folder name cannot hold as-is

    def __init__(self):
        self.calls = 0

    def estimate(self, pc1, pc2):
        self.calls += 1
        return np.full((len(pc1), 3), float(self.calls), np.float32)


def _clouds(seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((50, 3)), rng.random((40, 3))


def test_second_request_is_a_hit_and_returns_the_same_flow(tmp_path):
    est, cache = Counting(), FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    first = cache.flow(est, "0001", 0, 1, pc1, pc2)
    again = FlowCache(tmp_path).flow(est, "0001", 0, 1, pc1, pc2)
    np.testing.assert_array_equal(first, again)
    assert est.calls == 1 and cache.stats.misses == 1
    assert not list(tmp_path.rglob("*.tmp"))
    assert cache.path(est.cache_key, "0001", 0, 1).is_file()


def test_pairs_sequences_and_keys_are_separate_entries(tmp_path):
    est, cache = Counting(), FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    cache.flow(est, "0001", 0, 2, pc1, pc2)  # a 5 Hz pair is not the 10 Hz one
    cache.flow(est, "0002", 0, 1, pc1, pc2)
    other = Counting()
    other.cache_key = "other"
    cache.flow(other, "0001", 0, 1, pc1, pc2)
    assert est.calls == 3 and other.calls == 1


def test_changed_clouds_make_an_entry_stale(tmp_path):
    est, cache = Counting(), FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    flow = cache.flow(est, "0001", 0, 1, pc1[:30], pc2)  # e.g. another FoV margin
    assert est.calls == 2 and flow.shape == (30, 3)


def test_corrupt_entry_is_recomputed_and_disabled_cache_never_writes(tmp_path):
    est, cache = Counting(), FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    cache.path(est.cache_key, "0001", 0, 1).write_bytes(b"not an npz")
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    assert est.calls == 2
    off = FlowCache(None)
    off.flow(est, "0001", 0, 1, pc1, pc2)
    off.flow(est, "0001", 0, 1, pc1, pc2)
    assert est.calls == 4


def test_uncacheable_estimator_is_never_stored(tmp_path):
    est = Counting()
    est.cacheable = False
    cache = FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    cache.flow(est, "0001", 0, 1, pc1, pc2)
    assert est.calls == 2 and not list(tmp_path.rglob("*.npz"))


def test_an_entry_under_an_older_key_of_the_estimator_is_a_miss(tmp_path):
    """An estimator whose settings or code changed gets a new ``cache_key``: the entry its
    older key stored for the very same clouds (same digest) is never read."""
    from flowmot.cache import cloud_digest

    old, new = Counting(), Counting()
    old.cache_key, new.cache_key = "count-v1", "count-v2"
    cache = FlowCache(tmp_path)
    pc1, pc2 = _clouds()
    poison = np.full((len(pc1), 3), 99.0, np.float32)
    cache.store(old.cache_key, "0001", 0, 1, cloud_digest(pc1, pc2), poison)
    got = cache.flow(new, "0001", 0, 1, pc1, pc2)
    assert new.calls == 1 and cache.stats.hits == 0 and (got == 1.0).all()
    assert (cache.flow(old, "0001", 0, 1, pc1, pc2) == 99.0).all() and old.calls == 0
