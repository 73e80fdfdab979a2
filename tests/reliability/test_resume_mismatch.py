"""Resuming with other settings is refused, naming each; a damaged "complete" simulate root
is verified and redone."""

from __future__ import annotations

import fcntl
import hashlib
import shutil
from pathlib import Path

import pytest

from flowmot.flow.checkpoint import load_checkpoint, save_checkpoint
from tests.reliability.conftest import TINY_TRAIN, assert_one_line_error, run_cli


@pytest.fixture(scope="module")
def half_trained(flow_root, tmp_path_factory):
    """A checkpoint after epoch 1 of a 2-epoch run (as if interrupted)."""
    from flowmot.cli import main

    path = tmp_path_factory.mktemp("resume") / "run.pt"
    assert main(["train-flow", "--data", str(flow_root), "--out", str(path), "--epochs", "1",
                 "--lr", "0.002", "--seed", "3", *TINY_TRAIN]) == 0
    state = load_checkpoint(path)
    state["train_config"]["epochs"] = 2
    save_checkpoint(path, {k: v for k, v in state.items()
                           if k not in ("format", "format_version")})
    return path


@pytest.mark.parametrize("flags, named", [
    (["--lr", "0.01"], "lr 0.002 (asked 0.01)"),
    (["--model", "small"], "model 'tiny' (asked 'small')"),
    (["--seed", "4"], "seed 3 (asked 4)"),
    (["--split", "val"], "split 'train' (asked 'val')"),
    (["--epochs", "5", "--batch-size", "2"], "epochs 2 (asked 5), batch_size 1 (asked 2)"),
    (["--data", "OTHER"], "data "),
])
def test_resume_with_other_settings_is_refused(flags, named, half_trained, flow_root, tmp_path,
                                               capsys):
    out = tmp_path / "resumed.pt"
    shutil.copyfile(half_trained, out)
    before = out.read_bytes()
    if flags[0] == "--data":
        other = tmp_path / "other"
        shutil.copytree(flow_root, other)
        flags = ["--data", str(other)]
    else:
        flags = ["--data", str(flow_root), *flags]
    code, _, err = run_cli(capsys, "train-flow", *flags, "--out", out, "--resume", out,
                           "--no-progress", "--threads", "1")
    assert_one_line_error(code, err, str(out), named, "--resume")
    assert out.read_bytes() == before


def test_resume_with_the_same_or_no_settings_continues(half_trained, flow_root, tmp_path,
                                                       capsys):
    out = tmp_path / "resumed.pt"
    shutil.copyfile(half_trained, out)
    code, _, err = run_cli(capsys, "train-flow", "--data", flow_root, "--out", out,
                           "--resume", out, "--lr", "0.002", "--no-progress", "--threads", "1")
    assert code == 0, err
    assert load_checkpoint(out)["epoch"] == 2
    # and a finished run has nothing to resume: said, not a silent exit 0
    code, _, err = run_cli(capsys, "train-flow", "--data", flow_root, "--out", out,
                           "--resume", out, "--no-progress")
    assert_one_line_error(code, err, str(out), "nothing to resume")


# --- simulate: a root marked complete is verified on rerun ---------------------------------

SIM = ["--sequences", "1", "--frames", "3", "--lidar", "vlp16", "--no-progress"]


def _digest(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from flowmot.cli import main

    root = tmp_path_factory.mktemp("sim") / "root"
    assert main(["simulate", "--out", str(root), *SIM]) == 0
    return root, _digest(root)


@pytest.mark.parametrize("damage, named", [
    (lambda r: (r / "training/velodyne/0000/000001.bin").unlink(), "000001.bin is missing"),
    (lambda r: (r / "scene_flow/0000/000000.npz").write_bytes(b"PK"), "000000.npz has 2 bytes"),
    (lambda r: (r / "training/label_02/0000.txt").unlink(), "label_02/0000.txt is missing"),
])
def test_rerun_redoes_a_complete_sequence_whose_files_were_damaged(damage, named, simulated,
                                                                   tmp_path, capsys):
    original, digest = simulated
    root = tmp_path / "root"
    shutil.copytree(original, root)
    damage(root)
    code, _, err = run_cli(capsys, "simulate", "--out", root, *SIM)
    assert code == 0, err
    assert "warning: sequence 0000 was marked complete but" in err and named in err
    assert _digest(root) == digest  # redone to the same bytes


def test_rerun_of_an_intact_root_redoes_nothing(simulated, tmp_path, capsys, monkeypatch):
    original, digest = simulated
    root = tmp_path / "root"
    shutil.copytree(original, root)

    def fail(*args, **kwargs):
        raise AssertionError("an intact sequence was simulated again")

    monkeypatch.setattr("flowmot.datasets.layout.simulate_sequence", fail)
    code, _, err = run_cli(capsys, "simulate", "--out", root, *SIM)
    assert code == 0 and "warning" not in err, err
    assert _digest(root) == digest


def test_a_second_run_on_a_root_in_use_is_refused(simulated, tmp_path, capsys):
    original, _ = simulated
    root = tmp_path / "root"
    shutil.copytree(original, root)
    with open(root / ".flowmot" / "lock", "a+") as held:  # as a running simulate holds it
        fcntl.flock(held, fcntl.LOCK_EX)
        code, _, err = run_cli(capsys, "simulate", "--out", root, *SIM)
    assert_one_line_error(code, err, str(root), "another `flowmot simulate`")
