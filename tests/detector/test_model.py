"""The model JSON: round trip, and one-line errors naming the bad key."""

from __future__ import annotations

import json
import re

import pytest

from flowmot.cli import main
from flowmot.detector import DETECTORS, detector_model
from flowmot.detector.model import model_from_dict, read_model, write_model
from flowmot.errors import InputError

from .conftest import model_of, simple_model


def test_round_trip(tmp_path):
    model = model_of(simple_model())
    write_model(tmp_path / "m.json", model)
    back = read_model(tmp_path / "m.json")
    assert back.name == "toy" and back.categories["Car"] == model.categories["Car"]


def test_bundled_default_loads():
    for name in DETECTORS.names(stateful=True):
        assert set(detector_model(name).categories) == {"Car", "Pedestrian", "Cyclist"}


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["categories"]["Car"].pop("phi_radial"), "categories.Car.phi_radial' is missing"),
    (lambda d: d["categories"]["Car"].update(phi_radial=1.0), "categories.Car.phi_radial' = 1.0"),
    (lambda d: d["categories"]["Car"].update(ghost_survival=-0.1), "ghost_survival"),
    (lambda d: d["categories"]["Car"].update(sigma_radial=[0.1]), "sigma_radial' must be a list"),
    (lambda d: d["categories"]["Car"].update(z_std="big"), "z_std' must be a finite number"),
    (lambda d: d["categories"]["Car"].update(extra=1), "categories.Car.extra' is unknown"),
    (lambda d: d["categories"].update(Truck={}), "categories.Truck' is not one of"),
    (lambda d: d.pop("format"), "key 'format'"),
    (lambda d: d["categories"]["Car"].update(fp_range=[50.0, 5.0]), "fp_range"),
    (lambda d: d["categories"]["Car"].pop("yaw_phi"),
     "categories.Car.yaw_phi' is missing (a number in [0.0, 1.0))"),
    (lambda d: d["categories"]["Car"].update(tail_scale=0.5), "tail_scale' = 0.5 is out of range"),
    (lambda d: d["categories"]["Car"].update(tail_share=0.5, tail_scale=2.0),
     "tail_share' * 'categories.Car.tail_scale'^2 must be < 1"),
    (lambda d: d["categories"]["Car"].pop("score_track_share"),
     "categories.Car.score_track_share' is missing (a number in [0.0, 1.0))"),
    (lambda d: d["categories"]["Car"].update(score_miss_slope=-101.0),
     "score_miss_slope' = -101.0 is out of range [-100.0, 100.0]"),
    (lambda d: d["categories"]["Car"].update(shift_limit=0.0),
     "shift_limit' = 0.0 is out of range [0.1, 10.0]"),
    (lambda d: d["categories"]["Car"].pop("logit_track_std"),
     "categories.Car.logit_track_std' is missing (a number in [0.0, 10.0])"),
    (lambda d: d["categories"]["Car"].update(logit_track_std=-0.5),
     "logit_track_std' = -0.5 is out of range [0.0, 10.0]"),
    (lambda d: d["categories"]["Car"].update(score_poor_fit=200.0),
     "score_poor_fit' = 200.0 is out of range [-100.0, 100.0]"),
    (lambda d: d["categories"]["Car"].pop("score_confident"),
     "categories.Car.score_confident' is missing (a list of 2 numbers"),
])
def test_bad_model_names_the_key(edit, message):
    data = json.loads(json.dumps(model_of(simple_model()).as_dict()))
    edit(data)
    with pytest.raises(InputError, match=re.escape(message)):
        model_from_dict(data, "m.json")


def test_cli_rejects_a_bad_model_file_in_one_line(tmp_path, capsys):
    data = model_of(simple_model()).as_dict()
    del data["categories"]["Car"]["miss_stickiness"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    for argv in (["simulate", "--out", str(tmp_path / "sim"), "--no-progress"],
                 ["detect", "--data", str(tmp_path), "--no-progress"]):
        code = main([*argv, "--detector", str(tmp_path / "bad.json")])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1
        assert "bad.json" in err and "miss_stickiness" in err
    assert not (tmp_path / "sim").exists()


def test_simulate_pins_the_model_file_and_refuses_a_changed_one(tmp_path, capsys):
    from flowmot.detector import make_detector, pin_model_file

    path = tmp_path / "m.json"
    write_model(path, model_of(simple_model()))
    pinned = pin_model_file(str(path))
    assert pinned.startswith(f"{path}#sha256=")
    assert pin_model_file("pointrcnn-iid") == "pointrcnn-iid"
    make_detector(pinned)  # the same file loads
    write_model(path, model_of(simple_model(z_std=0.2)))
    with pytest.raises(InputError, match="changed since"):
        make_detector(pinned)
