"""FlowNet3D's training hyper-parameters, apart from the training loop so that reading them
(``flowmot train-flow --help``) imports no torch."""

from __future__ import annotations

from dataclasses import dataclass, field

from flowmot.config import option
from flowmot.flag_types import (
    finite_float,
    non_negative_int,
    positive_float,
    positive_int,
    seed_int,
)


@dataclass
class TrainConfig:
    """Training hyper-parameters: ``flowmot train-flow``'s flags (each field's docstring is
    its help, ``flowmot.config``), stored in every checkpoint (``train_config``)."""

    epochs: int = field(default=20, metadata=option(type=positive_int))
    """epochs"""
    batch_size: int = field(default=8, metadata=option(type=positive_int))
    """pairs per batch"""
    lr: float = field(default=1e-3, metadata=option(type=positive_float))
    """learning rate"""
    lr_step_epochs: int = field(default=10, metadata=option(type=positive_int))
    """epochs between learning-rate steps"""
    lr_gamma: float = field(default=0.7, metadata=option(
        type=finite_float(0.0, 1.0, lo_open=True)))
    """learning-rate factor every --lr-step-epochs, in (0, 1]"""
    weight_decay: float = field(default=1e-4, metadata=option(cli=False))
    """Adam's weight decay"""
    n_points: int = field(default=2048, metadata=option(type=positive_int))
    """points per frame, sampled at random"""
    loss: str = field(default="huber", metadata=option(choices=("huber", "l2", "epe")))
    """supervised loss"""
    huber_delta: float = field(default=1.0, metadata=option(cli=False))
    """Huber loss threshold, m"""
    moving_weight: float = field(default=1.0, metadata=option(type=finite_float(0.0)))
    """loss weight of world-moving points, >= 0 (static points weigh 1)"""
    ego_yaw_deg: float = field(default=0.0, metadata=option(type=finite_float(0.0, 180.0)))
    """augmentation: turn frame 2 of half the pairs by up to this many degrees about the
    sensor's z axis, truth adjusted (0: off)"""
    ego_compensation: bool = False
    """move pc1 by the ego pose first (truth in training, registration at inference); the
    network learns the residual flow"""
    ego_noise_m: float = field(default=0.0, metadata=option(type=finite_float(0.0, 5.0)))
    """augmentation: xy sigma of a simulated registration error, m"""
    ego_noise_deg: float = field(default=0.0, metadata=option(type=finite_float(0.0, 30.0)))
    """augmentation: yaw sigma of a simulated registration error, deg"""
    identity_prob: float = field(default=0.0, metadata=option(type=finite_float(0.0, 1.0)))
    """augmentation: share of identity pairs (a scan against itself), in [0, 1]"""
    range_noise_m: float = field(default=0.0, metadata=option(type=finite_float(0.0, 1.0)))
    """augmentation: frame-2 range noise, sigma drawn up to this, m"""
    beam_dropout: float = field(default=0.0, metadata=option(type=finite_float(0.0, 1.0)))
    """augmentation: frame-2 elevation bands dropped, share up to this"""
    self_supervised: bool = False
    """NN + cycle + smoothness loss instead of ground truth"""
    augment: bool = field(default=True, metadata=option(negate="--no-augment"))
    """no augmentation"""
    seed: int = field(default=0, metadata=option(type=seed_int))
    """seed of the initial weights, the pair order and the sampling"""
    model: str = field(default="small", metadata=option(choices=("full", "small", "tiny")))
    """full: published FlowNet3D table; small: half-width MLPs, published point counts
    (model.small_config); tiny: for tests"""
    radius_scale: float = field(default=1.0, metadata=option(type=positive_float))
    """multiply every ball-query radius (LiDAR scenes: 2)"""
    val_pairs: int = field(default=32, metadata=option(type=non_negative_int))
    """val pairs scored after each epoch (0: none)"""
    max_pairs: int = field(default=0, metadata=option(type=non_negative_int))
    """use only the first this many training pairs (0: all)"""
    amp: bool = field(default=True, metadata=option(negate="--no-amp"))
    """no mixed precision on CUDA"""
    num_workers: int = field(default=0, metadata=option(cli=False))
    """data-loader worker processes"""
