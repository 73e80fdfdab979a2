"""FlowNet3D (Liu, Qi, Guibas, CVPR 2019) as an ``nn.Module``, with its layer table as config.

The default :class:`FlowNet3DConfig` is the published training model (set conv 1024/256 ->
flow embedding -> set conv 64/16 -> three set upconv -> feature propagation -> head). With
``in_features=3`` (colour, as on FlyingThings3D) it has 1,235,075 parameters, the published
count. FlowMOT feeds xyz only (``in_features=0``). :func:`small_config` is the narrower,
lighter variant that a CPU can train.

Shapes: points are (B, N, 3) in any metric frame; both clouds are shifted by frame 1's mean
inside :meth:`FlowNet3D.forward`, so callers pass raw LiDAR-frame coordinates.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import torch
from torch import nn

from flowmot.flow import ops


@dataclass(frozen=True)
class SetConvSpec:
    """One set-abstraction (set conv) layer: FPS to ``npoint``, ball query, shared MLP, max."""

    npoint: int
    radius: float
    nsample: int
    mlp: tuple[int, ...]


@dataclass(frozen=True)
class UpConvSpec:
    """One set upconv layer: k-NN from the coarse set, MLP, max-pool, concat skip, MLP2."""

    nsample: int
    mlp: tuple[int, ...]
    mlp2: tuple[int, ...]


@dataclass(frozen=True)
class FlowNet3DConfig:
    """FlowNet3D layer table (defaults: the published ``model_concat_upsa`` layers)."""

    in_features: int = 0
    sa1: SetConvSpec = SetConvSpec(1024, 0.5, 16, (32, 32, 64))
    sa2: SetConvSpec = SetConvSpec(256, 1.0, 16, (64, 64, 128))
    fe_nsample: int = 64
    fe_mlp: tuple[int, ...] = (128, 128, 128)
    sa3: SetConvSpec = SetConvSpec(64, 2.0, 8, (128, 128, 256))
    sa4: SetConvSpec = SetConvSpec(16, 4.0, 8, (256, 256, 512))
    up1: UpConvSpec = UpConvSpec(8, (), (256, 256))
    up2: UpConvSpec = UpConvSpec(8, (128, 128, 256), (256,))
    up3: UpConvSpec = UpConvSpec(8, (128, 128, 256), (256,))
    fp_mlp: tuple[int, ...] = (256, 256)
    head_mlp: tuple[int, ...] = (128,)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain-dict form, stored in checkpoints."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FlowNet3DConfig:
        """Inverse of :meth:`to_dict`; raises ``TypeError``/``KeyError`` on a foreign dict."""
        d = dict(d)
        for key in ("sa1", "sa2", "sa3", "sa4"):
            s = dict(d[key])
            d[key] = SetConvSpec(int(s["npoint"]), float(s["radius"]), int(s["nsample"]),
                                 tuple(s["mlp"]))
        for key in ("up1", "up2", "up3"):
            s = dict(d[key])
            d[key] = UpConvSpec(int(s["nsample"]), tuple(s["mlp"]), tuple(s["mlp2"]))
        for key in ("fe_mlp", "fp_mlp", "head_mlp"):
            d[key] = tuple(d[key])
        return cls(**d)


def small_config(width: float = 0.5, npoint_scale: float = 1.0,
                 radius_scale: float = 1.0) -> FlowNet3DConfig:
    """The published table with MLPs ``width`` times as wide, ``npoint_scale`` as many points
    and ball-query radii ``radius_scale`` times as large (neighbour counts unchanged).
    """
    base = FlowNet3DConfig()

    def w(t: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(max(8, int(round(c * width))) for c in t)

    def sa(s: SetConvSpec) -> SetConvSpec:
        npoint = max(4, int(round(s.npoint * npoint_scale)))
        return SetConvSpec(npoint, s.radius * radius_scale, s.nsample, w(s.mlp))

    def up(u: UpConvSpec) -> UpConvSpec:
        return UpConvSpec(u.nsample, w(u.mlp), w(u.mlp2))

    return replace(base, sa1=sa(base.sa1), sa2=sa(base.sa2), sa3=sa(base.sa3), sa4=sa(base.sa4),
                   fe_mlp=w(base.fe_mlp), up1=up(base.up1), up2=up(base.up2), up3=up(base.up3),
                   fp_mlp=w(base.fp_mlp), head_mlp=w(base.head_mlp))


class SharedMLP(nn.Module):
    """Per-point Linear + BatchNorm + ReLU layers on the last axis (a 1x1 conv stack).

    In eval mode each BatchNorm is an affine map of its running statistics and is folded
    into the Linear before it (``W' = s W``, ``b' = s (b - mean) + beta``, ``s = gamma /
    sqrt(var + eps)``): one ``addmm`` per layer instead of a matmul and a normalisation,
    the same function up to float rounding. Without autograd the folded pair is kept and
    reused while the six tensors it is made of are the same storage at the same version
    (an in-place update such as ``load_state_dict`` or an optimiser step bumps the version,
    ``.to()`` makes new storage): the same values, without refolding the 48 layers of a
    FlowNet3D pass (~2 of ~75 CPU ms a whole-cloud pass on one core).
    """

    def __init__(self, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        for c in widths:
            layers += [nn.Linear(c_in, c), nn.BatchNorm1d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.layers = nn.ModuleList(layers)
        self.out_channels = c_in
        self._folded: dict[int, tuple[tuple, tuple[torch.Tensor, torch.Tensor]]] = {}

    def first_linear(self) -> nn.Linear:
        return self.layers[0]

    def affine(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Weight and bias of layer ``i``'s Linear, with its BatchNorm folded in (eval)."""
        lin, bn = self.layers[3 * i], self.layers[3 * i + 1]
        if self.training:
            return lin.weight, lin.bias
        parts = (lin.weight, lin.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var)
        key = None  # a kept tensor must not carry a graph; inference tensors have no version
        if not torch.is_grad_enabled():
            try:
                key = (bn.eps, *((t.data_ptr(), t._version) for t in parts))
            except RuntimeError:  # parameters made under torch.inference_mode
                key = None
            kept = self._folded.get(i)
            if key is not None and kept is not None and kept[0] == key:
                return kept[1]
        scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
        folded = (lin.weight * scale.unsqueeze(1),
                  (lin.bias - bn.running_mean) * scale + bn.bias)
        if key is not None:
            self._folded[i] = (key, folded)
        return folded

    def forward(self, x: torch.Tensor, skip_first_linear: bool = False) -> torch.Tensor:
        """Apply the layers; with ``skip_first_linear`` the input is already the output of
        :meth:`affine` ``(0)`` (the first Linear, and in eval its BatchNorm; see
        :func:`_split_linear`)."""
        shape = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for i in range(len(self.layers) // 3):
            first = skip_first_linear and i == 0
            if self.training:
                x = x if first else self.layers[3 * i](x)
                x = torch.relu(self.layers[3 * i + 1](x))
            elif first:
                x = torch.relu(x)
            else:
                w, b = self.affine(i)
                x = torch.addmm(b, x, w.t()).relu_()
        return x.reshape(*shape, x.shape[-1])


def _split_linear(mlp: SharedMLP, sizes: list[int]) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Column blocks of a shared MLP's first weight, one per concatenated input part, and
    its bias (both from :meth:`SharedMLP.affine`).

    A shared MLP's first layer on a group ``[a[idx], b]`` equals ``(a W_a)[idx] + b W_b``:
    applying the weight blocks per point *before* grouping is exact and avoids building the
    wide (B, M, K, C) concatenation, the costliest tensor in FlowNet3D.
    """
    w, bias = mlp.affine(0)
    return list(torch.split(w, sizes, dim=1)), bias


class SetConv(nn.Module):
    """Set abstraction: FPS centres, ball-query groups of (relative xyz, features), MLP, max."""

    def __init__(self, spec: SetConvSpec, c_in: int):
        super().__init__()
        self.spec = spec
        self.mlp = SharedMLP(c_in + 3, spec.mlp)

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor | None):
        return self.pool(xyz, feat, *self.groups(xyz))

    def groups(self, xyz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The centres (B, npoint, 3) and their ball-query groups (B, npoint, nsample)
        indices into ``xyz``): geometry only, so a caller can tell which input rows the
        layer reads before their features exist."""
        s = self.spec
        new_xyz = ops.gather_points(xyz, ops.farthest_point_sample(xyz, s.npoint))
        return new_xyz, ops.ball_query(new_xyz, xyz, s.radius, s.nsample)

    def pool(self, xyz: torch.Tensor, feat: torch.Tensor | None, new_xyz: torch.Tensor,
             idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The layer's (centres, pooled features) from :meth:`groups`' output."""
        if feat is None:
            (w_xyz,), bias = _split_linear(self.mlp, [3])
            per_point = torch.addmm(bias, xyz.reshape(-1, 3), w_xyz.t()).view(*xyz.shape[:2], -1)
        else:
            (w_xyz, w_feat), bias = _split_linear(self.mlp, [3, feat.shape[-1]])
            per_point = xyz @ w_xyz.t() + feat @ w_feat.t() + bias
        pre = ops.group(per_point, idx) - (new_xyz @ w_xyz.t()).unsqueeze(2)
        return new_xyz, self.mlp(pre, skip_first_linear=True).amax(2)


#: Frame-1 points whose flow-embedding groups are built at once in eval mode. The groups
#: (points x neighbours x channels) are the largest tensors of the network (4 MiB for 256
#: points, 64 neighbours and 64 channels); built whole, each fresh one is a new mapping
#: of the allocator whose pages fault in one by one, measured 25 ms of a 60 ms pass on
#: one core. In blocks of 32 points they stay in the allocator's heap and the cache, and
#: every output row is computed alike. Training builds them whole: BatchNorm's batch
#: statistics are taken over all rows.
FE_CHUNK_POINTS = 32


class FlowEmbedding(nn.Module):
    """For each frame-1 point: k-NN in frame 2, MLP on [f2, f1, p2 - p1], max-pool."""

    def __init__(self, nsample: int, c_feat: int, widths: tuple[int, ...]):
        super().__init__()
        self.nsample = nsample
        self.mlp = SharedMLP(2 * c_feat + 3, widths)

    def forward(self, xyz1, feat1, xyz2, feat2):
        _, idx = ops.knn(xyz1, xyz2, self.nsample)
        c = feat1.shape[-1]
        (w_f2, w_f1, w_xyz), bias = _split_linear(self.mlp, [c, c, 3])
        per_point2 = feat2 @ w_f2.t() + xyz2 @ w_xyz.t()
        per_point1 = feat1 @ w_f1.t() - xyz1 @ w_xyz.t() + bias
        rows = idx.shape[1] if self.training else FE_CHUNK_POINTS
        return torch.cat([self._pooled(per_point1[:, s:s + rows], per_point2,
                                       idx[:, s:s + rows])
                          for s in range(0, idx.shape[1], rows)], 1)

    def _pooled(self, per_point1: torch.Tensor, per_point2: torch.Tensor,
                idx: torch.Tensor) -> torch.Tensor:
        pre = ops.group(per_point2, idx) + per_point1.unsqueeze(2)
        return self.mlp(pre, skip_first_linear=True).amax(2)


class SetUpConv(nn.Module):
    """Set upconv: group coarse features by k-NN of the fine points, MLP, max, skip, MLP2."""

    def __init__(self, spec: UpConvSpec, c_coarse: int, c_skip: int):
        super().__init__()
        self.nsample = spec.nsample
        self.mlp = SharedMLP(c_coarse + 3, spec.mlp)
        self.mlp2 = SharedMLP(self.mlp.out_channels + c_skip, spec.mlp2)

    def forward(self, fine_xyz, coarse_xyz, coarse_feat, skip_feat, idx=None):
        """``idx``: the k-NN of ``fine_xyz`` among ``coarse_xyz`` (:meth:`neighbours`),
        when the caller has it."""
        if idx is None:
            idx = self.neighbours(fine_xyz, coarse_xyz)
        if not self.mlp.layers:
            rel = ops.group(coarse_xyz, idx) - fine_xyz.unsqueeze(2)
            x = torch.cat([ops.group(coarse_feat, idx), rel], -1).amax(2)
        else:
            (w_feat, w_xyz), bias = _split_linear(self.mlp, [coarse_feat.shape[-1], 3])
            per_point = coarse_feat @ w_feat.t() + coarse_xyz @ w_xyz.t() + bias
            pre = ops.group(per_point, idx) - (fine_xyz @ w_xyz.t()).unsqueeze(2)
            x = self.mlp(pre, skip_first_linear=True).amax(2)
        return self.mlp2(torch.cat([x, skip_feat], -1))


    def neighbours(self, fine_xyz: torch.Tensor, coarse_xyz: torch.Tensor) -> torch.Tensor:
        """(B, M, nsample) indices of the coarse points each fine point groups."""
        return ops.knn(fine_xyz, coarse_xyz, self.nsample)[1]


class FlowNet3D(nn.Module):
    """FlowNet3D: ``forward(pos1 (B,N1,3), pos2 (B,N2,3)) -> flow (B,N1,3)``."""

    def __init__(self, config: FlowNet3DConfig | None = None):
        super().__init__()
        cfg = config or FlowNet3DConfig()
        self.config = cfg
        c0 = cfg.in_features
        self.sa1 = SetConv(cfg.sa1, c0)
        c1 = cfg.sa1.mlp[-1]
        self.sa2 = SetConv(cfg.sa2, c1)
        c2 = cfg.sa2.mlp[-1]
        self.fe = FlowEmbedding(cfg.fe_nsample, c2, cfg.fe_mlp)
        cfe = cfg.fe_mlp[-1]
        self.sa3 = SetConv(cfg.sa3, cfe)
        c3 = cfg.sa3.mlp[-1]
        self.sa4 = SetConv(cfg.sa4, c3)
        c4 = cfg.sa4.mlp[-1]
        self.up1 = SetUpConv(cfg.up1, c4, c3)
        self.up2 = SetUpConv(cfg.up2, self.up1.mlp2.out_channels, c2 + cfe)
        self.up3 = SetUpConv(cfg.up3, self.up2.mlp2.out_channels, c1)
        self.fp = SharedMLP(self.up3.mlp2.out_channels + c0, cfg.fp_mlp)
        self.head = SharedMLP(self.fp.out_channels, cfg.head_mlp)
        self.out = nn.Linear(self.head.out_channels, 3)

    def forward(
        self,
        pos1: torch.Tensor,
        pos2: torch.Tensor,
        feat1: torch.Tensor | None = None,
        feat2: torch.Tensor | None = None,
        at: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Predict the scene flow of every ``pos1`` point (same frame and units as inputs),
        or with ``at`` ((B, M) indices into ``pos1``) of those points only, (B, M, 3).

        ``at`` gives the same values as indexing the full output. In eval mode every layer
        whose rows are read one by one downstream runs only at the rows that are: the final
        layers at the requested points, the last set upconv at the level-1 points they
        interpolate from, the second at the level-2 points those group, and the flow
        embedding at those and at the members of the third set conv's groups (the only
        other reader of its rows). Training computes every row: BatchNorm's batch
        statistics are taken over all of them.
        """
        centre = pos1.mean(1, keepdim=True)
        p1, p2 = pos1 - centre, pos2 - centre
        l1_xyz1, l1_f1 = self.sa1(p1, feat1)
        l2_xyz1, l2_f1 = self.sa2(l1_xyz1, l1_f1)
        l1_xyz2, l1_f2 = self.sa1(p2, feat2)
        l2_xyz2, l2_f2 = self.sa2(l1_xyz2, l1_f2)
        if at is not None:
            p1 = ops.gather_points(p1, at)
            feat1 = None if feat1 is None else ops.gather_points(feat1, at)
        dist, idx = ops.knn(p1, l1_xyz1, min(3, l1_xyz1.shape[1]))
        l3_centres = self.sa3.groups(l2_xyz1)
        l1_rows = l2_rows = emb_rows = None  # None: every row
        up3_idx = None
        if at is not None and not self.training:
            l1_rows = _fewer_rows(idx, l1_xyz1.shape[1])
            up3_idx = self.up3.neighbours(_take(l1_xyz1, l1_rows), l2_xyz1)
            l2_rows = _fewer_rows(up3_idx, l2_xyz1.shape[1])
            if l2_rows is not None:
                emb_rows = _fewer_rows(torch.cat([l2_rows, l3_centres[1].reshape(-1)]),
                                       l2_xyz1.shape[1])
        emb = _at_rows(self.fe, emb_rows, l2_xyz1.shape[1],
                       l2_xyz1, l2_f1, (l2_xyz2, l2_f2))
        l3_xyz, l3_f = self.sa3.pool(l2_xyz1, emb, *l3_centres)
        l4_xyz, l4_f = self.sa4(l3_xyz, l3_f)
        u3 = self.up1(l3_xyz, l4_xyz, l4_f, l3_f)
        u2 = _at_rows(self.up2, l2_rows, l2_xyz1.shape[1],
                      l2_xyz1, torch.cat([l2_f1, emb], -1), (l3_xyz, u3), skip_last=True)
        u1 = _at_rows(self.up3, l1_rows, l1_xyz1.shape[1], l1_xyz1, l1_f1, (l2_xyz1, u2),
                      skip_last=True, idx=up3_idx)
        x = ops.interpolate(ops.inverse_distance_weights(dist), idx, u1)
        if feat1 is not None:
            x = torch.cat([x, feat1], -1)
        return self.out(self.head(self.fp(x)))


def _fewer_rows(idx: torch.Tensor, n: int) -> torch.Tensor | None:
    """The distinct rows of ``idx`` (over the batch), or None when that is all ``n``."""
    rows = torch.unique(idx)
    return None if len(rows) == n else rows


def _take(x: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
    return x if rows is None else x[:, rows]


def _at_rows(layer: nn.Module, rows: torch.Tensor | None, n: int, xyz: torch.Tensor,
             feat: torch.Tensor, other: tuple, skip_last: bool = False,
             idx: torch.Tensor | None = None) -> torch.Tensor:
    """A per-point layer's (B, n, C) output computed at ``rows`` only (the others zero,
    never read), or at every row when ``rows`` is None. The flow embedding takes
    ``(xyz, feat, *other)``; a set upconv ``(xyz, *other, feat)`` (``skip_last``), with
    its neighbours ``idx`` of the rows when the caller has them."""
    x, f = _take(xyz, rows), _take(feat, rows)
    if skip_last:
        part = layer(x, *other, f, idx=idx)
    else:
        part = layer(x, f, *other)
    if rows is None:
        return part
    out = part.new_zeros(part.shape[0], n, part.shape[-1])
    out[:, rows] = part
    return out


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters (weights, biases, BN gamma/beta)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
