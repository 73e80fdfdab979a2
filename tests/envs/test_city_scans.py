"""The city's scans against the real KITTI raw sample (skipped when the sample is absent):
the scan-statistics targets of docs/lidar_sim.md on the 40 scans `flowmot scan-stats`
picks from `flowmot simulate --env city --sequences 4 --frames 100 --seed 0`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from envs import make_lidar_env
from envs.world import STATIC_WORLD
from flowmot.datasets.export import sequence_seeds
from flowmot.scan_stats import aggregate, scan_statistics, summarise

SAMPLE = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
          / "kitti-raw-2011_09_26-sample")


def _city_statistics(seed: int, sequences: int = 4, frames: int = 100) -> dict:
    """The statistics of the scans scan-stats picks (40, evenly) from simulate's root, cast
    from the same episodes (simulate's seeds; the noise drawn per frame) without writing it."""
    picked = set(np.unique(np.linspace(0, sequences * frames - 1, 40).round().astype(int)))
    stats = []
    for index in range(sequences):
        env = make_lidar_env("city", {**STATIC_WORLD["city"], "observation": "truth"})
        env.reset(seed=sequence_seeds(seed, index)[0])
        for frame in range(frames):
            if frame:
                env.step(0)
            if index * frames + frame in picked:
                stats.append(scan_statistics(env.labels(flow=False)["lidar"]["points"]))
        env.close()
    return aggregate(stats)


@pytest.mark.slow
@pytest.mark.skipif(not SAMPLE.is_dir(), reason="no shared KITTI raw sample")
def test_city_scans_meet_the_scan_targets():
    real = summarise(SAMPLE, max_scans=40)
    city = _city_statistics(0)
    assert abs(city["points"] / real["points"] - 1) <= 0.05
    assert abs(city["no_return_share"] / real["no_return_share"] - 1) <= 0.05
    assert city["share_beyond_60m"] <= 0.005
    assert abs(city["low_clutter_share"] - real["low_clutter_share"]) <= 0.10
    thick, real_thick = city["patch_thickness_median"], real["patch_thickness_median"]
    assert real_thick / 1.5 <= thick <= real_thick * 1.5
    assert abs(city["intensity_median"] - real["intensity_median"]) <= 0.05
    assert abs(city["ground_intensity_median"] - real["ground_intensity_median"]) <= 0.05
    spreads = [(city["bins"][b]["ground_spread"], real["bins"][b]["ground_spread"])
               for b in real["bins"]]
    assert sum(r / 1.5 <= s <= r * 1.5 for s, r in spreads) >= 6
