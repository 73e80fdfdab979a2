"""`flowmot train-flow`: train or fine-tune FlowNet3D on a root's scene-flow pairs."""

from __future__ import annotations

import argparse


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
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--split", default="train")
    parser.add_argument(
        "--model",
        choices=["full", "small", "tiny"],
        default="small",
        help="full: published FlowNet3D table; small: half-width MLPs, published point counts",
    )
    parser.add_argument(
        "--radius-scale",
        type=float,
        default=1.0,
        help="multiply every ball-query radius (LiDAR scenes: 2)",
    )
    parser.add_argument("--n-points", type=int, default=2048, help="points per frame")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--lr-step-epochs", type=int, default=10)
    parser.add_argument("--lr-gamma", type=float, default=0.7)
    parser.add_argument("--loss", choices=["huber", "l2", "epe"], default="huber")
    parser.add_argument(
        "--moving-weight",
        type=float,
        default=1.0,
        help="loss weight of world-moving points (static points weigh 1)",
    )
    parser.add_argument(
        "--ego-yaw-deg",
        type=float,
        default=0.0,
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
    parser.add_argument("--ego-noise-m", type=float, default=0.0,
                        help="augmentation: xy sigma of a simulated registration error [m]")
    parser.add_argument("--ego-noise-deg", type=float, default=0.0,
                        help="augmentation: yaw sigma of a simulated registration error [deg]")
    parser.add_argument("--identity-prob", type=float, default=0.0,
                        help="augmentation: share of identity pairs (a scan against itself)")
    parser.add_argument("--range-noise-m", type=float, default=0.0,
                        help="augmentation: frame-2 range noise, sigma drawn up to this [m]")
    parser.add_argument("--beam-dropout", type=float, default=0.0,
                        help="augmentation: frame-2 elevation bands dropped, share up to this")
    parser.add_argument("--no-augment", action="store_true")
    parser.add_argument("--val-pairs", type=int, default=32)
    parser.add_argument("--max-pairs", type=int, default=0, help="0: all training pairs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-amp", action="store_true", help="no mixed precision on CUDA")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")


def run(args: argparse.Namespace) -> int:
    import torch

    from flowmot.flow.train import TrainConfig, train

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    cfg = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        lr_step_epochs=args.lr_step_epochs,
        lr_gamma=args.lr_gamma,
        n_points=args.n_points,
        loss=args.loss,
        moving_weight=args.moving_weight,
        ego_yaw_deg=args.ego_yaw_deg,
        ego_compensation=args.ego_compensation,
        ego_noise_m=args.ego_noise_m,
        ego_noise_deg=args.ego_noise_deg,
        identity_prob=args.identity_prob,
        range_noise_m=args.range_noise_m,
        beam_dropout=args.beam_dropout,
        self_supervised=args.self_supervised,
        augment=not args.no_augment,
        seed=args.seed,
        model=args.model,
        radius_scale=args.radius_scale,
        val_pairs=args.val_pairs,
        max_pairs=args.max_pairs,
        amp=not args.no_amp,
    )
    train(
        args.data,
        args.out,
        cfg,
        device=args.device,
        split=args.split,
        init=args.init,
        resume=args.resume,
        progress=not args.no_progress,
    )
    return 0
