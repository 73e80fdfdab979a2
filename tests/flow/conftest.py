"""Shared fixtures for the flow tests: one torch thread, a tiny synthetic root."""

from __future__ import annotations

import pytest
import torch

from flowmot.flow.synthetic import SyntheticConfig, write_dataset

torch.set_num_threads(1)

TINY_SENSOR = SyntheticConfig(n_beams=16, azimuth_steps=512, azimuth_half_deg=60.0,
                              max_range=40.0)


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    """Three sequences of 3 frames (2 train, 1 val), a few thousand points per frame."""
    root = tmp_path_factory.mktemp("flowroot")
    write_dataset(root, n_sequences=3, n_frames=3, seed=5, val_fraction=0.34, cfg=TINY_SENSOR)
    return root
