"""flowmot detector-check: replay, track with both trackers, evaluate, compare."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowmot.cli import main
from flowmot.detector.model import N_RANGE
from flowmot.experiments.detector_check import (
    CheckConfig,
    detector_check,
    format_check,
    within_target,
)

from .conftest import model_of, simple_model, write_label_root

# A detector that finds every object exactly, with no false positive.
PERFECT = model_of(simple_model(
    logit_range=(30.0,) * N_RANGE, logit_occlusion=(0.0,) * 4, logit_truncation=(0.0,) * 3,
    sigma_radial=(0.0,) * N_RANGE, sigma_lateral=(0.0,) * N_RANGE, size_bias_std=0.0,
    size_noise_std=0.0, z_std=0.0, yaw_std=0.0, fp_transient_rate=0.0, ghost_birth_rate=0.0),
    "perfect")


def test_a_perfect_detector_tracks_perfectly_with_both_trackers(tmp_path):
    labels = write_label_root(tmp_path / "labels", n_tracks=4, n_frames=25)
    per_seed = detector_check(labels, CheckConfig(detector=PERFECT, seeds=(0,),
                                                  categories=("Car",)),
                              work=tmp_path / "work", progress=False)
    for tracker in ("ab3dmot", "flowmot"):
        loose = per_seed[0][("Car", 0.25, tracker)]
        assert loose["FP"] == 0 and loose["FRAG"] == 0 and loose["IDS"] == 0, loose
        strict = per_seed[0][("Car", 0.7, tracker)]
        assert strict["FP"] == 0, (tracker, strict)  # every output box is the label itself
    assert not (labels / "detection").exists()  # the label root is never written
    assert "F - A" in format_check(per_seed, "perfect")


@pytest.mark.parametrize("metric, value, real, ok", [
    ("sAMOTA", 86.0, 87.72, True), ("sAMOTA", 85.0, 87.72, False),
    ("MOTA", 81.5, 78.59, True), ("MOTA", 82.0, 78.59, False),
    ("FRAG", 50, 34, True), ("FRAG", 52, 34, False), ("FRAG", 22, 34, False),
    ("FP", 540, 715, True), ("FP", 530, 715, False), ("IDS", 3, 0, None)])
def test_targets(metric, value, real, ok):
    assert within_target(metric, value, real) is ok


def test_the_command_prints_the_table_and_writes_json(tmp_path, capsys):
    labels = write_label_root(tmp_path / "labels", n_tracks=3, n_frames=15)
    out = tmp_path / "c.json"
    assert main(["detector-check", "--data", str(labels), "--seeds", "0", "--category", "Car",
                 "--json", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Car 0.7" in printed and "targets met" in printed
    figures = json.loads(out.read_text())[0]
    assert np.isfinite(figures["Car 0.25 ab3dmot"]["sAMOTA"])
