"""Fused BatchNorm + ReLU over the last axis of a (P, C) tensor, fast on CPU.

PyTorch's CPU batch norm on channel-last (P, C) input is memory-bound and slow (about 8x
slower than on channel-first input at FlowNet3D's sizes, see ``benchmarks/bench_flow.py``).
FlowNet3D's shared MLPs apply Linear -> BN -> ReLU to (points x neighbours, C) tensors, so
this module computes the per-channel sums as matrix-vector products (BLAS, multi-threaded)
and fuses the ReLU, with a hand-written backward. Numerically it is the same batch norm as
``nn.BatchNorm1d`` (biased batch variance for normalising, unbiased for the running
variance); the parameters and buffers stay in an ``nn.BatchNorm1d`` so state dicts are
standard. On CUDA, or in eval mode, the stock operators are used.
"""

from __future__ import annotations

import torch
from torch import nn


class _BNReLUFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, eps):
        p = x.shape[0]
        ones = x.new_ones(p)
        mean = torch.mv(x.t(), ones) / p
        xc = x - mean
        var = torch.mv((xc * xc).t(), ones) / p
        invstd = torch.rsqrt(var + eps)
        y = torch.addcmul(bias, xc, invstd * weight).relu_()
        ctx.save_for_backward(xc, y, invstd, weight)
        return y, mean, var

    @staticmethod
    def backward(ctx, dy, _dmean, _dvar):
        xc, y, invstd, weight = ctx.saved_tensors
        p = xc.shape[0]
        ones = xc.new_ones(p)
        g = dy * (y > 0)
        sum_g = torch.mv(g.t(), ones)
        sum_gxc = torch.mv((g * xc).t(), ones)
        dbeta = sum_g
        dgamma = sum_gxc * invstd
        k1 = weight * invstd
        k2 = -k1 * invstd * invstd * sum_gxc / p
        dx = torch.addcmul(-k1 * sum_g / p, g, k1)
        dx.addcmul_(xc, k2)
        return dx, dgamma, dbeta, None


def bn_relu(x: torch.Tensor, bn: nn.BatchNorm1d) -> torch.Tensor:
    """``relu(bn(x))`` for x of shape (P, C); updates ``bn``'s running statistics in training."""
    if not bn.training or x.device.type != "cpu" or x.shape[0] < 2 or x.dtype != torch.float32:
        return torch.relu(bn(x))
    y, mean, var = _BNReLUFunction.apply(x, bn.weight, bn.bias, bn.eps)
    with torch.no_grad():
        p = x.shape[0]
        m = 0.1 if bn.momentum is None else bn.momentum
        bn.num_batches_tracked += 1
        bn.running_mean.mul_(1 - m).add_(mean, alpha=m)
        bn.running_var.mul_(1 - m).add_(var * (p / (p - 1)), alpha=m)
    return y
