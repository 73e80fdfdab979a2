"""Training: loss goes down, checkpoints round-trip, resume is exact, bad checkpoints, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from flowmot.cli import main
from flowmot.errors import InputError
from flowmot.flow.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from flowmot.flow.data import FlowPairDataset, pair_files
from flowmot.flow.losses import self_supervised_loss, supervised_loss
from flowmot.flow.model import FlowNet3D
from flowmot.flow.train import TrainConfig, model_config, train

TINY = dict(model="tiny", n_points=256, batch_size=2, val_pairs=1, augment=True)


def test_few_steps_lower_the_loss(tiny_root):
    torch.manual_seed(0)
    model = FlowNet3D(model_config("tiny")).train()
    ds = FlowPairDataset(pair_files(tiny_root, "train")[:2], n_points=256)
    p1, p2, gt, _ = (torch.stack(x) for x in zip(*[ds[0], ds[1]], strict=True))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(12):
        loss = supervised_loss(model(p1, p2), gt)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.7 * losses[0]


def test_self_supervised_loss_is_finite_and_differentiable(tiny_root):
    model = FlowNet3D(model_config("tiny")).train()
    ds = FlowPairDataset(pair_files(tiny_root, "train")[:1], n_points=128)
    p1, p2, _, _ = (x.unsqueeze(0) for x in ds[0])
    loss = self_supervised_loss(model, p1, p2, model(p1, p2))
    loss.backward()
    assert torch.isfinite(loss) and model.out.weight.grad.abs().sum() > 0


def test_checkpoint_round_trip_and_resume_is_exact(tiny_root, tmp_path):
    straight, part = tmp_path / "straight.pt", tmp_path / "part.pt"
    train(tiny_root, straight, TrainConfig(epochs=2, **TINY), log=lambda *_: None)
    train(tiny_root, part, TrainConfig(epochs=1, **TINY), log=lambda *_: None)
    ck1 = load_checkpoint(part)
    assert ck1["epoch"] == 1 and "git_commit" in ck1 and "val" in ck1["history"][0]
    # resume from epoch 1 with epochs=2 stored? the stored config says 1: extend it
    ck1["train_config"]["epochs"] = 2
    save_checkpoint(part, {k: v for k, v in ck1.items() if k not in ("format", "format_version")})
    train(tiny_root, part, TrainConfig(), resume=part, log=lambda *_: None)
    a, b = load_checkpoint(straight), load_checkpoint(part)
    assert [h["batch_losses"] for h in a["history"]] == [h["batch_losses"] for h in b["history"]]
    for k, v in a["state_dict"].items():
        torch.testing.assert_close(b["state_dict"][k], v, atol=0, rtol=0)
    # save -> load -> identical outputs
    m1, m2 = model_from_checkpoint(a).eval(), model_from_checkpoint(b).eval()
    x1, x2 = torch.randn(1, 300, 3) * 5, torch.randn(1, 300, 3) * 5
    with torch.no_grad():
        assert torch.equal(m1(x1, x2), m2(x1, x2))


def test_init_fine_tunes_from_checkpoint(tiny_root, tmp_path):
    base, tuned = tmp_path / "base.pt", tmp_path / "tuned.pt"
    train(tiny_root, base, TrainConfig(epochs=1, **TINY), log=lambda *_: None)
    train(tiny_root, tuned, TrainConfig(epochs=1, lr=1e-9, **TINY), init=base, log=lambda *_: None)
    a, b = load_checkpoint(base)["state_dict"], load_checkpoint(tuned)["state_dict"]
    w = "out.weight"
    assert torch.allclose(a[w], b[w], atol=1e-5)  # tiny lr: starts from the init weights


def test_an_ego_compensated_init_needs_ego_compensation(tiny_root, tmp_path):
    base = tmp_path / "ec.pt"
    train(tiny_root, base, TrainConfig(epochs=1, ego_compensation=True, **TINY),
          log=lambda *_: None)
    with pytest.raises(InputError, match="--ego-compensation"):
        train(tiny_root, tmp_path / "plain.pt", TrainConfig(epochs=1, **TINY), init=base,
              log=lambda *_: None)
    assert not (tmp_path / "plain.pt").exists()
    train(tiny_root, tmp_path / "ok.pt", TrainConfig(epochs=1, ego_compensation=True, **TINY),
          init=base, log=lambda *_: None)
    assert load_checkpoint(tmp_path / "ok.pt")["train_config"]["ego_compensation"]


def test_several_roots_pool_their_training_pairs(tiny_root, tmp_path):
    one, two = tmp_path / "one.pt", tmp_path / "two.pt"
    cfg = dict(TINY, val_pairs=0)
    train(tiny_root, one, TrainConfig(epochs=1, **cfg), log=lambda *_: None)
    train([tiny_root, tiny_root], two, TrainConfig(epochs=1, **cfg), log=lambda *_: None)
    n_one = len(load_checkpoint(one)["history"][0]["batch_losses"])
    ck_two = load_checkpoint(two)
    assert len(ck_two["history"][0]["batch_losses"]) == 2 * n_one
    assert ck_two["data_root"] == [str(tiny_root), str(tiny_root)]


def test_validation_comes_from_the_first_root_with_a_val_split(tiny_root, tmp_path):
    no_val = tmp_path / "no_val"
    (no_val / "scene_flow" / "0000").mkdir(parents=True)
    src = pair_files(tiny_root, "train")[0]
    (no_val / "scene_flow" / "0000" / src.name).write_bytes(src.read_bytes())
    (no_val / "splits").mkdir()
    (no_val / "splits" / "train.txt").write_text("0000\n")
    (no_val / "splits" / "val.txt").write_text("")
    out = tmp_path / "v.pt"
    train([no_val, tiny_root], out, TrainConfig(epochs=1, **TINY), log=lambda *_: None)
    assert "val" in load_checkpoint(out)["history"][0]


def test_bad_checkpoints(tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(InputError, match="corrupt.pt: not a readable checkpoint"):
        load_checkpoint(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(InputError, match="not a FlowNet3D checkpoint"):
        load_checkpoint(foreign)
    other = tmp_path / "other.pt"
    tiny = FlowNet3D(model_config("tiny"))
    save_checkpoint(
        other, {"model_config": model_config("small").to_dict(), "state_dict": tiny.state_dict()}
    )
    with pytest.raises(InputError, match="do not match the FlowNet3D architecture"):
        model_from_checkpoint(load_checkpoint(other), other)


def test_cli_train_and_eval(tiny_root, tmp_path, capsys):
    ck = tmp_path / "cli.pt"
    assert (
        main(
            [
                "train-flow",
                "--data",
                str(tiny_root),
                "--out",
                str(ck),
                "--epochs",
                "1",
                "--model",
                "tiny",
                "--n-points",
                "256",
                "--batch-size",
                "2",
                "--val-pairs",
                "1",
            ]
        )
        == 0
    )
    out = tmp_path / "m.json"
    for est in ("flownet3d", "nn", "zero", "truth"):
        assert (
            main(
                [
                    "eval-flow",
                    "--data",
                    str(tiny_root),
                    "--estimator",
                    est,
                    "--checkpoint",
                    str(ck),
                    "--json",
                    str(out),
                    "--n-points",
                    "512",
                ]
            )
            == 0
        )
        res = json.loads(out.read_text())
        assert res["estimator"] == est and res["pairs"] == 2
        assert {"EPE3D", "Acc3DS", "Acc3DR", "Outliers"} <= set(res)
        if est == "truth":
            assert res["EPE3D"] == 0 and res["Acc3DS"] == 1
        if est == "zero":
            assert res["Acc3DS"] < 0.5 and res["moving"]["points"] > 0
    assert "moving" in capsys.readouterr().out
    assert main(["eval-flow", "--data", str(tmp_path / "nowhere")]) == 2
    assert (
        main(["eval-flow", "--data", str(tiny_root), "--checkpoint", str(tmp_path / "none.pt")])
        == 2
    )
    assert "train-flow" in capsys.readouterr().err


def test_cli_bad_pair_file_names_file_and_key(tmp_path, capsys):
    seq = tmp_path / "scene_flow" / "0000"
    seq.mkdir(parents=True)
    np.savez(
        seq / "000000.npz", pos1=np.zeros((5, 3), np.float32), flow=np.zeros((5, 3), np.float32)
    )
    assert (
        main(["eval-flow", "--data", str(tmp_path), "--split", "all", "--estimator", "zero"]) == 2
    )
    err = capsys.readouterr().err
    errors = [ln for ln in err.replace("\r", "\n").splitlines() if "error" in ln]
    assert len(errors) == 1 and errors[0].endswith("000000.npz: missing key 'pos2'")


def test_moving_points_get_the_moving_weight(tiny_root):
    from flowmot.flow.data import load_pair, prepare_pair

    files = pair_files(tiny_root, "train")[:1]
    heavy = FlowPairDataset(files, n_points=256, moving_weight=4.0)
    _, _, _, weight = heavy[0]
    item = prepare_pair(load_pair(files[0]))
    assert set(weight.unique().tolist()) <= {1.0, 4.0}
    if item.moving is not None and item.moving.any():
        assert (weight == 4.0).any()
    _, _, _, plain = FlowPairDataset(files, n_points=256)[0]
    assert (plain == 1.0).all()


def test_no_progress_silences_the_bars(tiny_root, tmp_path, capsys):
    ck = tmp_path / "quiet.pt"
    train_args = ["train-flow", "--data", str(tiny_root), "--out", str(ck), "--epochs", "1"]
    train_args += ["--model", "tiny", "--n-points", "128", "--batch-size", "2", "--val-pairs", "0"]
    eval_args = ["eval-flow", "--data", str(tiny_root), "--estimator", "nn"]
    assert main(train_args) == 0 and main(eval_args) == 0
    assert "it/s" in capsys.readouterr().err  # bars are on by default
    assert main([*train_args, "--no-progress"]) == 0
    assert main([*eval_args, "--no-progress"]) == 0
    assert "it/s" not in capsys.readouterr().err
