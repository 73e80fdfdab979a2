"""examples/live_env.py: FlowMOT online on the live env, frame by frame, no file written."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("highway_env")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "live_env.py"


def _example():
    spec = importlib.util.spec_from_file_location("live_env_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tracks_the_live_env_without_writing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    example = _example()
    steps, covered = [], []
    for step, gt in example.track_live(6, lidar="vlp16", flow="nn", seed=1):
        steps.append(step)
        covered.append(example.matched(step.tracklets.boxes_lidar, gt))
    assert [s.index for s in steps] == list(range(6))
    assert steps[0].flow is None
    for prev, step in zip(steps, steps[1:], strict=False):
        assert step.flow.shape == (len(prev.points), 3)
        read = np.isfinite(step.flow).all(axis=1)  # asked for near the tracklets: NaN elsewhere
        assert read.any() and np.isnan(step.flow[~read]).all()
    assert min(covered[1:]) >= 1  # the tracklets sit on real cars
    # a car seen from the start keeps its id (no switch while it is matched every frame)
    first = set(steps[2].tracklets.track_ids.tolist())
    assert first & set(steps[-1].tracklets.track_ids.tolist())
    assert not any(tmp_path.iterdir())  # nothing written
