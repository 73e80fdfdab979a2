"""The city's scans against the real KITTI raw sample (skipped when the sample is absent):
the scan-statistics targets of docs/lidar_sim.md on the root of `flowmot simulate --env
city --sequences 4 --frames 100 --seed 0` (the 40 scans `flowmot scan-stats` picks)."""

from __future__ import annotations

from pathlib import Path

import pytest

from envs.world import STATIC_WORLD
from flowmot.datasets import SimulationSettings, simulate_dataset
from flowmot.scan_stats import summarise

SAMPLE = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
          / "kitti-raw-2011_09_26-sample")


@pytest.mark.slow
@pytest.mark.skipif(not SAMPLE.is_dir(), reason="no shared KITTI raw sample")
def test_city_scans_meet_the_scan_targets(tmp_path):
    real = summarise(SAMPLE, max_scans=40)
    settings = SimulationSettings(env="city", seed=0, env_config=dict(STATIC_WORLD["city"]))
    simulate_dataset(tmp_path / "city", settings, show_progress=False)
    city = summarise(tmp_path / "city", max_scans=40)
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
