"""`flowmot train-flow`: train or fine-tune FlowNet3D on a root's scene-flow pairs."""

from __future__ import annotations

import argparse

from flowmot.cli.args import thread_count


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from flowmot.config import add_arguments as add_config_arguments
    from flowmot.flow.train_config import TrainConfig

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
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--split", default=None,
                        help="split to train on (train; with --resume: the checkpoint's)")
    add_config_arguments(parser, TrainConfig)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--threads", type=thread_count, default=0,
                        help="torch CPU threads (0: default)")


def run(args: argparse.Namespace) -> int:
    import torch

    from flowmot.config import given
    from flowmot.flow.train import TrainConfig, train
    from flowmot.io import check_output_file

    check_output_file(args.out, "--out")
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    # the flags typed: with --resume each must match the checkpoint (a different --lr or
    # --seed is refused, not silently replaced by the stored value)
    requested = given(TrainConfig, args)
    if args.split is not None:
        requested["split"] = args.split
    train(args.data, args.out, TrainConfig(**given(TrainConfig, args)), device=args.device,
          split=args.split, init=args.init, resume=args.resume,
          progress=not args.no_progress, requested=requested)
    return 0
