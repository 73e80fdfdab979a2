"""End to end on tiny simulated roots: the fine-tune-then-evaluate recipe, the demo, a sweep.

These run the real sub-commands in-process (simulate -> train-flow -> eval-flow
-> track -> evaluate) on a few VLP-16 frames, so every stage reads what the
previous one wrote, exactly as a user's shell session would.
"""

import json

import pytest

from flowmot.cli import main

pytest.importorskip("flowmot.flow")

TINY_SIM = [
    "--sequences",
    "2",
    "--frames",
    "10",
    "--lidar",
    "vlp16",
    "--seed",
    "1",
    "--no-progress",
]


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--out", str(root), *TINY_SIM]) == 0
    return root


def test_fine_tune_then_track_and_evaluate(tiny_root, tmp_path):
    from flowmot.flow.checkpoint import SHIPPED

    ckpt = tmp_path / "ft.pt"
    assert (
        main(
            [
                "train-flow",
                "--data",
                str(tiny_root),
                "--out",
                str(ckpt),
                "--init",
                str(SHIPPED),
                "--ego-compensation",
                "--epochs",
                "1",
                "--max-pairs",
                "4",
                "--n-points",
                "512",
                "--batch-size",
                "2",
                "--val-pairs",
                "2",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    assert ckpt.is_file()
    flow_json = tmp_path / "flow.json"
    assert (
        main(
            [
                "eval-flow",
                "--data",
                str(tiny_root),
                "--split",
                "val",
                "--estimator",
                "flownet3d",
                "--checkpoint",
                str(ckpt),
                "--n-points",
                "512",
                "--max-pairs",
                "3",
                "--json",
                str(flow_json),
            ]
        )
        == 0
    )
    flow_metrics = json.loads(flow_json.read_text())
    assert flow_metrics["estimator"] == "flownet3d" and flow_metrics["pairs"] == 3
    assert 0 <= flow_metrics["EPE3D"] < 5.0
    results = tmp_path / "res"
    assert (
        main(
            [
                "track",
                "--data",
                str(tiny_root),
                "--out",
                str(results),
                "--split",
                "val",
                "--tracker",
                "flowmot",
                "--flow",
                "flownet3d",
                "--checkpoint",
                str(ckpt),
                "--category",
                "Car",
                "--quiet",
            ]
        )
        == 0
    )
    mot_json = tmp_path / "mot.json"
    assert (
        main(
            [
                "evaluate",
                "--data",
                str(tiny_root),
                "--results",
                str(results),
                "--split",
                "val",
                "--category",
                "Car",
                "--json",
                str(mot_json),
                "--no-plot",
            ]
        )
        == 0
    )
    car = json.loads(mot_json.read_text())["Car"]
    assert car["frames"] == 10
    assert 0.0 <= car["sAMOTA"] <= 1.0 and car["TP"] > 0


def test_demo_prints_the_table_and_draws(tmp_path, capsys):
    out = tmp_path / "demo"
    (out / "something").mkdir(parents=True)  # non-empty: the demo must use a fresh subfolder
    assert (
        main(
            [
                "demo",
                "--out",
                str(out),
                "--sequences",
                "1",
                "--frames",
                "8",
                "--lidar",
                "vlp16",
                "--flow",
                "nn",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    for line_start in (
        "FlowMOT     10Hz",
        "AB3DMOT     10Hz",
        "FlowMOT      5Hz",
        "AB3DMOT      5Hz",
    ):
        assert line_start in printed
    run = out / "run-1"
    pngs = sorted((run / "pictures").glob("*.png"))
    assert len(pngs) == 4  # 8 frames at 10 Hz -> 4 kept at 5 Hz
    assert list((run / "pictures").glob("*.gif"))


def test_sweep_resumes_without_recomputing(tmp_path):
    argv = [
        "sweep",
        "--out",
        str(tmp_path),
        "--hz",
        "10",
        "5",
        "--speed-scale",
        "1.0",
        "--seeds",
        "1",
        "--tracker",
        "flowmot",
        "ab3dmot",
        "--flow",
        "nn",
        "--sequences",
        "1",
        "--frames",
        "8",
        "--lidar",
        "vlp16",
    ]
    assert main(argv) == 0
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert record["seeds"] == [0]
    rows = record["cells"]
    assert len(rows) == 4  # 2 rates x (FlowMOT nn + AB3DMOT)
    cells = sorted((tmp_path / "cells").glob("*.json"))
    stamps = [c.stat().st_mtime_ns for c in cells]
    assert main(argv) == 0
    assert [c.stat().st_mtime_ns for c in cells] == stamps  # finished cells not recomputed
    assert (tmp_path / "sweep_highway_vs_hz.png").is_file()
