"""`flowmot train-flow`: train or fine-tune FlowNet3D on a root's scene-flow pairs."""

from __future__ import annotations

import argparse

from flowmot.cli.args import (
    finite_float,
    non_negative_int,
    positive_float,
    positive_int,
    seed_int,
    thread_count,
)

# flag dest -> TrainConfig field, for the flags whose default is TrainConfig's. Their argparse
# default is None, so `run` knows which were given: with --resume those must match the
# checkpoint (a different --lr or --seed is refused, not silently replaced).
_CONFIG_FLAGS = ("epochs", "batch_size", "lr", "lr_step_epochs", "lr_gamma", "n_points", "loss",
                 "moving_weight", "ego_yaw_deg", "seed", "model", "radius_scale", "val_pairs",
                 "max_pairs", "ego_noise_m", "ego_noise_deg", "identity_prob", "range_noise_m",
                 "beam_dropout")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        required=True,
        nargs="+",
        metavar="ROOT",
        help="root(s) holding scene_flow/ and splits/; several roots pool their training pairs "
        "and the first with a val split validates",
    )
    parser.add_argument("--out", required=True, help="checkpoint written after every epoch")
    parser.add_argument("--init", help="checkpoint to fine-tune from (weights + model config)")
    parser.add_argument("--resume", help="checkpoint of an interrupted run to continue exactly")
    parser.add_argument("--epochs", type=positive_int, default=None, help="epochs (20)")
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--split", default=None,
                        help="split to train on (train; with --resume: the checkpoint's)")
    parser.add_argument(
        "--model",
        choices=["full", "small", "tiny"],
        default=None,
        help="full: published FlowNet3D table; small (default): half-width MLPs, published "
        "point counts",
    )
    parser.add_argument(
        "--radius-scale",
        type=positive_float,
        default=None,
        help="multiply every ball-query radius (1; LiDAR scenes: 2)",
    )
    parser.add_argument("--n-points", type=positive_int, default=None,
                        help="points per frame (2048)")
    parser.add_argument("--batch-size", type=positive_int, default=None, help="(8)")
    parser.add_argument("--lr", type=positive_float, default=None, help="learning rate (1e-3)")
    parser.add_argument("--lr-step-epochs", type=positive_int, default=None, help="(10)")
    parser.add_argument("--lr-gamma", type=finite_float(0.0, 1.0, lo_open=True), default=None,
                        help="learning-rate factor every --lr-step-epochs, in (0, 1] (0.7)")
    parser.add_argument("--loss", choices=["huber", "l2", "epe"], default=None,
                        help="(huber)")
    parser.add_argument(
        "--moving-weight",
        type=finite_float(0.0),
        default=None,
        help="loss weight of world-moving points, >= 0 (1; static points weigh 1)",
    )
    parser.add_argument(
        "--ego-yaw-deg",
        type=finite_float(0.0, 180.0),
        default=None,
        help="augmentation: turn frame 2 of half the pairs by up to this many degrees about the "
        "sensor's z axis, truth adjusted (0: off)",
    )
    parser.add_argument(
        "--self-supervised",
        action="store_true",
        help="NN + cycle + smoothness loss instead of ground truth",
    )
    parser.add_argument("--ego-compensation", action="store_true",
                        help="move pc1 by the ego pose first (truth in training, registration "
                        "at inference); the network learns the residual flow")
    parser.add_argument("--ego-noise-m", type=finite_float(0.0, 5.0), default=None,
                        help="augmentation: xy sigma of a simulated registration error, m (0)")
    parser.add_argument("--ego-noise-deg", type=finite_float(0.0, 30.0), default=None,
                        help="augmentation: yaw sigma of a simulated registration error, deg (0)")
    parser.add_argument("--identity-prob", type=finite_float(0.0, 1.0), default=None,
                        help="augmentation: share of identity pairs (a scan against itself), "
                        "in [0, 1] (0)")
    parser.add_argument("--range-noise-m", type=finite_float(0.0, 1.0), default=None,
                        help="augmentation: frame-2 range noise, sigma drawn up to this, m (0)")
    parser.add_argument("--beam-dropout", type=finite_float(0.0, 1.0), default=None,
                        help="augmentation: frame-2 elevation bands dropped, share up to this (0)")
    parser.add_argument("--no-augment", action="store_true")
    parser.add_argument("--val-pairs", type=non_negative_int, default=None,
                        help="val pairs scored after each epoch (32; 0: none)")
    parser.add_argument("--max-pairs", type=non_negative_int, default=None,
                        help="0 (default): all training pairs")
    parser.add_argument("--seed", type=seed_int, default=None, help="(0)")
    parser.add_argument("--no-amp", action="store_true", help="no mixed precision on CUDA")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--threads", type=thread_count, default=0,
                        help="torch CPU threads (0: default)")


def run(args: argparse.Namespace) -> int:
    import torch

    from flowmot.flow.train import TrainConfig, train
    from flowmot.io import check_output_file

    check_output_file(args.out, "--out")
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    given = {name: getattr(args, name) for name in _CONFIG_FLAGS
             if getattr(args, name) is not None}
    flags = {"self_supervised": args.self_supervised, "augment": not args.no_augment,
             "amp": not args.no_amp, "ego_compensation": args.ego_compensation}
    requested = dict(given)
    if args.split is not None:
        requested["split"] = args.split
    if args.self_supervised:
        requested["self_supervised"] = True
    if args.no_augment:
        requested["augment"] = False
    if args.ego_compensation:
        requested["ego_compensation"] = True
    cfg = TrainConfig(**given, **flags)
    train(
        args.data,
        args.out,
        cfg,
        device=args.device,
        split=args.split,
        init=args.init,
        resume=args.resume,
        progress=not args.no_progress,
        requested=requested,
    )
    return 0
