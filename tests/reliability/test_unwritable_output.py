"""Output places that cannot be written: one line naming the path and the reason, exit 2,
nothing half-written and no empty ``--out`` left behind."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowmot import kitti
from tests.reliability.conftest import TINY_TRAIN, assert_one_line_error, fill, run_cli


def _track(root, out, *extra):
    return ["track", "--data", root, "--out", out, "--quiet", "--tracker", "ab3dmot", *extra]


@pytest.fixture
def results(track_root, tmp_path, capsys):
    """A finished `track` results folder."""
    out = tmp_path / "results"
    assert run_cli(capsys, *_track(track_root, out))[0] == 0
    return out


def _places(kind, readonly_dir, tmp_path):
    if kind == "read-only":
        return readonly_dir / "out", "cannot write"
    existing = tmp_path / "a_file"
    existing.write_text("not a folder\n")
    return existing, "not a folder"


@pytest.mark.parametrize("kind", ["read-only", "a file"])
@pytest.mark.parametrize("command", ["track", "simulate", "sweep"])
def test_out_folder_that_cannot_be_a_folder(command, kind, track_root, readonly_dir, tmp_path,
                                            capsys):
    out, reason = _places(kind, readonly_dir, tmp_path)
    argv = {
        "track": _track(track_root, out),
        "simulate": ["simulate", "--out", out, "--sequences", "1", "--frames", "2",
                     "--lidar", "vlp16", "--no-progress"],
        "sweep": ["sweep", "--out", out, "--seeds", "1", "--hz", "10", "--speed-scale", "1",
                  "--tracker", "ab3dmot", "--frames", "2", "--sequences", "1"],
    }[command]
    code, _, err = run_cli(capsys, *argv)
    assert_one_line_error(code, err, str(out), reason)
    if kind == "read-only":
        assert not out.exists()


@pytest.mark.parametrize("command", ["track", "simulate", "train-flow"])
def test_out_on_a_full_disk(command, track_root, flow_root, full_dir, capsys):
    fill(full_dir)
    out = full_dir / "out"
    argv = {"track": _track(track_root, out),
            "simulate": ["simulate", "--out", out, "--sequences", "1", "--frames", "2",
                         "--lidar", "vlp16", "--no-progress"],
            "train-flow": ["train-flow", "--data", flow_root, "--out", out / "m.pt",
                           "--epochs", "1", *TINY_TRAIN]}[command]
    code, _, err = run_cli(capsys, *argv)
    assert_one_line_error(code, err, str(out), "no space left")
    assert not out.exists()


def test_failed_track_leaves_no_empty_out_it_created(track_root, tmp_path, capsys):
    """A run that fails after creating --out (a corrupt scan met mid-sequence) removes it."""
    root = tmp_path / "root"
    for part in ("training", "detection", "splits"):
        import shutil

        shutil.copytree(track_root / part, root / part)
    bad = kitti.velodyne_path(root, "0000", 4)
    points = np.fromfile(bad, "<f4")
    points[5] = np.nan
    points.tofile(bad)
    out = tmp_path / "new" / "out"
    code, _, err = run_cli(capsys, "track", "--data", root, "--out", out, "--quiet",
                           "--flow", "zero")
    assert_one_line_error(code, err, str(bad), "non-finite")
    assert not out.exists() and not out.parent.exists()


@pytest.mark.parametrize("flag", ["--out", "--json", "default"])
def test_evaluate_output_places(flag, results, track_root, readonly_dir, tmp_path, capsys):
    argv = ["evaluate", "--data", track_root, "--results", results, "--no-hota", "--no-plot"]
    if flag == "--out":
        argv += ["--out", readonly_dir / "eval"]
    elif flag == "--json":
        argv += ["--json", readonly_dir / "m.json"]
    else:  # RESULTS/eval itself read-only
        (results / "eval").mkdir()
        eval_dir = results / "eval"
        argv += []
        import subprocess

        if subprocess.run(["mount", "--bind", "-o", "ro", str(readonly_dir), str(eval_dir)],
                          capture_output=True).returncode != 0:
            pytest.skip("cannot bind-mount a read-only folder here")
    try:
        code, out, err = run_cli(capsys, *argv)
        assert_one_line_error(code, err, "cannot write")
        assert out == ""  # stopped before evaluating, not after printing the table
    finally:
        if flag == "default":
            import subprocess

            subprocess.run(["umount", "-l", str(results / "eval")], capture_output=True)


def test_eval_flow_json_unwritable(flow_root, readonly_dir, tmp_path, capsys):
    code, out, err = run_cli(capsys, "eval-flow", "--data", flow_root, "--estimator", "zero",
                             "--json", readonly_dir / "m.json", "--no-progress")
    assert_one_line_error(code, err, str(readonly_dir / "m.json"), "cannot write")
    folder = tmp_path / "is_a_folder.json"
    folder.mkdir()
    code, out, err = run_cli(capsys, "eval-flow", "--data", flow_root, "--estimator", "zero",
                             "--json", folder, "--no-progress")
    assert_one_line_error(code, err, str(folder), "is a folder")


def test_train_flow_out_read_only(flow_root, readonly_dir, capsys):
    code, _, err = run_cli(capsys, "train-flow", "--data", flow_root, "--out",
                           readonly_dir / "m.pt", "--epochs", "1", *TINY_TRAIN)
    assert_one_line_error(code, err, str(readonly_dir / "m.pt"), "cannot write")


def test_train_flow_checkpoint_on_a_full_disk(flow_root, full_dir, capsys):
    """torch.save into a full file system: ENOSPC named with the path, no partial file."""
    code, _, err = run_cli(capsys, "train-flow", "--data", flow_root, "--out",
                           full_dir / "m.pt", "--epochs", "1", *TINY_TRAIN)
    assert_one_line_error(code, err, str(full_dir / "m.pt"), "no space left")
    assert sorted(p.name for p in full_dir.iterdir()) == []  # no temporary file left


def test_read_only_cache_falls_back_with_a_warning(track_root, readonly_dir, tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = run_cli(capsys, "track", "--data", track_root, "--out", out, "--quiet",
                           "--flow", "nn", "--cache", readonly_dir)
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "warning:" in line and "cache" in line]
    assert len(warnings) == 1 and str(readonly_dir) in warnings[0], err
    record = json.loads((out / "run.json").read_text())
    assert record["timing"]["flow_pairs_computed"] == 5  # every pair computed, none stored
