"""Fit the stateful detector model to matched labels and detections (``flowmot fit-detector``).

Each parameter comes from the statistic it controls (:class:`~flowmot.detector.model.
CategoryModel` has the meanings):

- detection log-odds: logistic regression (Newton, small ridge) of "label matched" on
  one-hot range bin, occlusion and truncation level; the miss chain's stickiness (two
  values, linear in the miss rate) by maximum likelihood over consecutive labelled frames
  of a track, given those rates;
- centre-error std per range bin of the radial / lateral errors; ``phi``: the lag-1
  autocorrelation of the errors divided by their bin's std;
- size: the per-track bias variance is the autocovariance of the relative size error at a
  long lag (10 frames, where the AR part has died out), the rest is AR(1) noise whose
  ``phi_size`` makes the lag-1 autocovariance come out as measured;
- false positives: FP/frame ``F``, persistence ``P`` and ghost survival ``s`` (share of FPs
  linked to the previous frame that are also linked to the next) give the ghost count
  ``G = P F / s``, birth rate ``G (1 - s)`` and transient rate ``F - G``;
- scores: the TP scores' plane against the object's miss rate and the probability that
  the box is in the poor-fit regime (least squares: mean, slope and the regime's shift),
  the std of what is left and its per-track share (one minus the within-track variance
  over the total); the ordinary FP scores, the confident ghosts' scores and their share
  from a two-component normal mixture of the FP scores (:func:`fit_fp_scores`);
- per-track detectability: the std of a per-track offset of the detection log-odds by
  maximum likelihood over each track's miss chain, the offset integrated out
  (:func:`fit_track_std`); the log-odds are then a track's own, not the population's;
- heading and flips: the lag-1 autocorrelation of the heading error and of flips; the
  poor-fit regime from the kurtosis of the normalised centre errors; the slow centre-error
  share from their lag-10 autocorrelation (:func:`fit_memory`);
- the centre-error limit: a limit shows as errors piling up at one normalised shift along
  the box's axes (:func:`fit_shift_limit`); without a pile-up there is none (10).
"""

from __future__ import annotations

import numpy as np

from flowmot.detector.model import (
    N_OCCLUSION,
    N_RANGE,
    N_TRUNCATION,
    CategoryModel,
    DetectorModel,
)
from flowmot.detector.stateful import miss_probability, range_bin, track_scale
from flowmot.detector.stats import Matches, autocorrelation, lag_pairs, tp_errors

LONG_LAG = 10
TAIL_SHARE = 0.1  # share of frames in the poor-fit regime when one is fitted
PHI_SLOW = 0.96  # lag-1 of the slow centre-error component when one is fitted
TRIM = 6.0  # normalised centre errors beyond this many std are mismatches, not the regime
MIN_EXCESS = 1.15  # kurtosis over a normal law's below which no poor-fit regime is fitted
RIDGE = 1e-2


def design(range_m: np.ndarray, occluded: np.ndarray, truncated: np.ndarray) -> np.ndarray:
    """One-hot features ``(N, 7 + 3 + 2)``: range bin, occlusion 1-3, truncation 1-2."""
    n = len(range_m)
    x = np.zeros((n, N_RANGE + N_OCCLUSION - 1 + N_TRUNCATION - 1))
    x[np.arange(n), range_bin(range_m)] = 1.0
    occ, trunc = np.clip(occluded, 0, 3), np.clip(truncated, 0, 2)
    x[occ > 0, N_RANGE + occ[occ > 0] - 1] = 1.0
    x[trunc > 0, N_RANGE + N_OCCLUSION - 1 + trunc[trunc > 0] - 1] = 1.0
    return x


def logistic_fit(x: np.ndarray, target: np.ndarray | None = None, *,
                 counts: np.ndarray | None = None, offset: np.ndarray | float = 0.0,
                 iterations: int = 100) -> np.ndarray:
    """Coefficients ``w`` with ``X^T sigmoid(X w + offset) = X^T target`` (+ a small ridge).

    With 0/1 ``target`` this is the maximum-likelihood logistic regression; with ``counts``
    (the feature sums to reach, e.g. published recall x labels per range bin) it calibrates
    the model to those marginals on the given rows.
    """
    w = np.zeros(x.shape[1])
    goal = x.T @ target if counts is None else np.asarray(counts, dtype=np.float64)
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(x @ w + offset, -30, 30)))
        grad = goal - x.T @ p - RIDGE * w
        hess = (x * (p * (1 - p))[:, None]).T @ x + RIDGE * np.eye(len(w))
        step = np.linalg.solve(hess, grad)
        w += step
        if np.max(np.abs(step)) < 1e-8:
            break
    return np.clip(w, -30.0, 30.0)


def split_logits(w: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """(logit_range, logit_occlusion, logit_truncation) from the design's coefficients."""
    r = tuple(float(v) for v in w[:N_RANGE])
    o = (0.0,) + tuple(float(v) for v in w[N_RANGE:N_RANGE + N_OCCLUSION - 1])
    t = (0.0,) + tuple(float(v) for v in w[N_RANGE + N_OCCLUSION - 1:])
    return r, o, t


def fit_stickiness(m: Matches, p_miss: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood (rho at m = 0, rho at m = 1) of the miss chain over consecutive
    labelled frames of each track, given the stationary miss rates (coarse-to-fine grid)."""
    i, j = lag_pairs(m.seq, m.track, m.frame, 1)
    missed = m.det < 0
    prev, now, pm = missed[i], missed[j], p_miss[j]

    def loglik(rho: tuple[float, float]) -> float:
        q = np.clip(miss_probability(pm, rho, prev), 1e-9, 1 - 1e-9)
        return float(np.sum(np.where(now, np.log(q), np.log1p(-q))))

    best, step = (0.5, 0.5), 0.25
    while step > 0.004:
        grid = [(a, b) for a in np.clip(best[0] + step * np.arange(-4, 5), 0, 0.98)
                for b in np.clip(best[1] + step * np.arange(-4, 5), 0, 0.98)]
        best = max(grid, key=loglik)
        step /= 3
    return float(best[0]), float(best[1])


def binned_std(values: np.ndarray, range_m: np.ndarray, min_count: int = 5
               ) -> tuple[float, ...]:
    """Std of ``values`` per range bin; bins with fewer than ``min_count`` rows take the
    nearest filled bin's value (0 when none)."""
    bins = range_bin(range_m)
    std = np.full(N_RANGE, np.nan)
    for b in range(N_RANGE):
        sel = bins == b
        if sel.sum() >= min_count:
            std[b] = np.std(values[sel])
    filled = np.flatnonzero(np.isfinite(std))
    if not len(filled):
        return (0.0,) * N_RANGE
    for b in np.flatnonzero(~np.isfinite(std)):
        std[b] = std[filled[np.argmin(np.abs(filled - b))]]
    return tuple(float(v) for v in std)


def _lag_cov(e: dict[str, np.ndarray], values: np.ndarray, lag: int) -> float:
    i, j = lag_pairs(e["seq"], e["track"], e["frame"], lag)
    if len(i) < 3:
        return 0.0
    mu = values.mean()
    return float(np.mean((values[i] - mu) * (values[j] - mu)))


def _corr_phi(value: float | None) -> float:
    return float(np.clip(0.0 if value is None or not np.isfinite(value) else value, 0.0, 0.99))


def fit_category(m: Matches) -> CategoryModel:
    """The :class:`CategoryModel` that best explains one category's matches."""
    matched = (m.det >= 0).astype(np.float64)
    x = design(m.range, m.occluded, m.truncated)
    w = logistic_fit(x, matched)
    p_miss = 1.0 / (1.0 + np.exp(np.clip(x @ w, -30, 30)))
    rho, track_std, track_z = fit_stickiness(m, p_miss), 0.0, np.zeros(len(p_miss))
    for _ in range(TRACK_ROUNDS):  # the chain's memory and the tracks' spread, in turn
        track_std, track_z = fit_track_std(m, x @ w, rho)
        if track_std == 0:
            break
        p_miss = 1.0 / (1.0 + np.exp(np.clip(track_scale(track_std) * (x @ w)
                                             + track_std * track_z, -30, 30)))
        rho = fit_stickiness(m, p_miss)
    w = w * track_scale(track_std)  # a track's own log-odds, not the population's
    logit_r, logit_o, logit_t = split_logits(w)

    e = tp_errors(m)
    sig_r = binned_std(e["radial"], e["range"])
    sig_l = binned_std(e["lateral"], e["range"])
    i, j = lag_pairs(e["seq"], e["track"], e["frame"], 1)

    # scale-free AR state: divide by the fitted std at the label's range
    bins = range_bin(e["range"])
    radial = e["radial"] / np.maximum(np.asarray(sig_r)[bins], 1e-9)
    lateral = e["lateral"] / np.maximum(np.asarray(sig_l)[bins], 1e-9)
    rel = e["rel_size"] - e["rel_size"].mean(axis=0) if len(e["rel_size"]) else e["rel_size"]
    var = float(np.mean(rel**2)) if len(rel) else 0.0
    bias_var = float(np.clip(np.mean([_lag_cov(e, rel[:, k], LONG_LAG) for k in range(3)])
                             if len(rel) else 0.0, 0.0, var))
    noise_var = max(var - bias_var, 1e-12)
    c1 = np.mean([_lag_cov(e, rel[:, k], 1) for k in range(3)]) if len(rel) else 0.0
    phi_size = _corr_phi((c1 - bias_var) / noise_var)

    fp = ~m.det_tp
    n_fp = int(fp.sum())
    fp_rate = n_fp / max(m.n_frames, 1)
    base = int(m.fp_has_prev.sum())
    persistence = float((fp & m.fp_prev & m.fp_has_prev).sum()) / base if base else 0.0
    linked = fp & m.fp_prev
    survival = float((linked & m.fp_next).sum() / linked.sum()) if linked.sum() else 0.0
    survival = float(np.clip(survival, 0.0, 0.98))
    ghosts = min(persistence * fp_rate / survival, fp_rate) if survival > 0 else 0.0
    fp_range = np.hypot(m.det_boxes[fp, 0], m.det_boxes[fp, 1])
    if len(fp_range) > 1:  # a uniform band with the FP ranges' mean and std
        near = max(0.0, fp_range.mean() - np.sqrt(3) * fp_range.std())
        far = max(near + 1.0, fp_range.mean() + np.sqrt(3) * fp_range.std())
    else:
        near, far = 5.0, 60.0
    tp_s, fp_s = e["score"], m.det_score[fp]
    memory = fit_memory(e, radial, lateral, (i, j))
    return CategoryModel(
        logit_range=logit_r, logit_occlusion=logit_o, logit_truncation=logit_t,
        miss_stickiness=rho, sigma_radial=sig_r, sigma_lateral=sig_l,
        phi_radial=memory.pop("phi_radial"), phi_lateral=memory.pop("phi_lateral"),
        size_bias_std=float(np.sqrt(bias_var)), size_noise_std=float(np.sqrt(noise_var)),
        phi_size=phi_size, z_std=float(np.std(e["dz"])) if len(e["dz"]) else 0.0,
        yaw_std=float(np.std(e["yaw"][~e["flip"]])) if (~e["flip"]).sum() > 1 else 0.0,
        flip_prob=float(e["flip"].mean()) if len(e["flip"]) else 0.0,
        fp_transient_rate=float(fp_rate - ghosts), ghost_birth_rate=float(ghosts * (1 - survival)),
        ghost_survival=survival, ghost_jitter=_ghost_jitter(m),
        fp_range=(float(near), float(far)),
        **fit_tp_scores(e, p_miss[m.tp_pairs()[0]],
                        poor_fit_posterior(radial, lateral, memory["tail_scale"])),
        **fit_fp_scores(tp_s, fp_s, ghosts, fp_rate),
        shift_limit=fit_shift_limit(m), logit_track_std=track_std, **memory,
    )


def _pair_corr(v: np.ndarray, pairs: tuple[np.ndarray, np.ndarray]) -> float:
    i, j = pairs
    ok = len(i) > 2 and np.std(v[i]) > 0 and np.std(v[j]) > 0
    return float(np.corrcoef(v[i], v[j])[0, 1]) if ok else 0.0


def _tail_scale(z: np.ndarray) -> float:
    """The poor-fit regime's scale that gives the normalised errors' kurtosis, its share
    fixed at :data:`TAIL_SHARE` (1: no excess kurtosis)."""
    z = z[np.abs(z) <= TRIM]  # mismatched pairs (an FP overlapping a label) are no regime
    if len(z) < 10:
        return 1.0
    excess = float(np.mean(z**4) / np.mean(z**2) ** 2 / 3.0)  # 1 for a normal law
    if excess < MIN_EXCESS:
        return 1.0
    scales = np.linspace(1.0, np.sqrt(0.95 / TAIL_SHARE), 400)
    good2 = (1.0 - TAIL_SHARE * scales**2) / (1.0 - TAIL_SHARE)
    kurtosis = TAIL_SHARE * scales**4 + (1.0 - TAIL_SHARE) * good2**2
    return float(scales[np.argmin(np.abs(kurtosis - excess))])


def _regime_stickiness(z: np.ndarray, pairs: tuple[np.ndarray, np.ndarray], scale: float
                       ) -> float:
    """The regime chain's rho from the lag-1 autocorrelation of the squared normalised
    errors: for ``z = s x`` (x Gaussian with lag-1 r, s the regime scale),
    ``corr(z^2) = ((1 + var(s^2) rho)(1 + 2 r^2) - 1) / (3 E[s^4] - 1)``."""
    g2 = (1.0 - TAIL_SHARE * scale**2) / (1.0 - TAIL_SHARE)
    s4 = TAIL_SHARE * scale**4 + (1.0 - TAIL_SHARE) * g2**2
    var_s2 = s4 - 1.0
    if var_s2 <= 1e-9:
        return 0.0
    r = _pair_corr(z, pairs)
    c = _pair_corr(z**2, pairs)
    return _corr_phi(((c * (3.0 * s4 - 1.0) + 1.0) / (1.0 + 2.0 * r**2) - 1.0) / var_s2)


def fit_memory(e: dict[str, np.ndarray], radial: np.ndarray, lateral: np.ndarray,
               pairs: tuple[np.ndarray, np.ndarray]) -> dict[str, float]:
    """Heading memory and flips, the poor-fit regime and the slow centre-error component.

    ``radial`` / ``lateral``: the centre errors divided by their range bin's std; ``pairs``:
    consecutive TP frames of a track. The regime's scale comes from the errors' kurtosis
    (:func:`_tail_scale`), its stickiness from their squares' lag-1 autocorrelation. The
    regime scales every error, which lowers a lag-k autocorrelation by ``E[s_t s_t+k] =
    E[s]^2 + (1 - E[s]^2) rho^k``; divided by that, the slow component (lag-1 fixed at
    :data:`PHI_SLOW`) has its share from the lag-10 autocorrelation, where the fast AR(1)
    has died out, and the fast ``phi`` is what is left of the lag-1 one.
    """
    scale = _tail_scale(np.concatenate([radial, lateral]))
    rho = _regime_stickiness(radial, pairs, scale)
    good = np.sqrt((1.0 - TAIL_SHARE * scale**2) / (1.0 - TAIL_SHARE))
    mean_s = TAIL_SHARE * scale + (1.0 - TAIL_SHARE) * good if scale > 1.0 else 1.0

    def kept(lag: int) -> float:
        return mean_s**2 + (1.0 - mean_s**2) * rho**lag

    far = [autocorrelation(e, key, LONG_LAG) or 0.0 for key in ("radial", "lateral")]
    share = float(np.clip(np.mean(far) / kept(LONG_LAG) / PHI_SLOW**LONG_LAG, 0.0, 0.9))
    fast = [(_pair_corr(v, pairs) / kept(1) - share * PHI_SLOW) / (1.0 - share)
            for v in (radial, lateral)]
    flips = e["flip"].astype(np.float64)
    rate = float(flips.mean()) if len(flips) else 0.0
    i, j = pairs
    again = float(flips[j][flips[i] > 0].mean()) if (flips[i] > 0).any() else rate
    steady = e["yaw"] - np.median(e["yaw"]) if len(e["yaw"]) else e["yaw"]
    spread = 1.4826 * np.median(np.abs(steady)) if len(steady) else 0.0
    calm = (np.abs(steady[i]) <= TRIM * spread) & (np.abs(steady[j]) <= TRIM * spread)
    return {"phi_radial": _corr_phi(fast[0]), "phi_lateral": _corr_phi(fast[1]),
            "yaw_phi": _corr_phi(_pair_corr(steady, (i[calm], j[calm])) / kept(1)),
            "flip_stickiness": _corr_phi((again - rate) / (1.0 - rate) if rate < 1 else 0.0),
            "tail_share": TAIL_SHARE if scale > 1.0 else 0.0, "tail_scale": scale,
            "tail_stickiness": rho if scale > 1.0 else 0.0,
            "slow_share": share, "phi_slow": PHI_SLOW if share > 0 else 0.0}


def poor_fit_posterior(radial: np.ndarray, lateral: np.ndarray, scale: float) -> np.ndarray:
    """Probability that each TP's box is in the poor-fit regime given its normalised centre
    error (radial, lateral), from the regime's share :data:`TAIL_SHARE` and ``scale``: the
    two scaled normal laws' densities weighed by their shares (0 without a regime)."""
    if scale <= 1.0 or not len(radial):
        return np.zeros(len(radial))
    good = np.sqrt((1.0 - TAIL_SHARE * scale**2) / (1.0 - TAIL_SHARE))
    d2 = np.minimum(radial**2 + lateral**2, TRIM**2)

    def log_density(c: float) -> np.ndarray:
        return -0.5 * d2 / c**2 - 2.0 * np.log(c)

    odds = (np.log(TAIL_SHARE / (1.0 - TAIL_SHARE)) + log_density(scale) - log_density(good))
    return 1.0 / (1.0 + np.exp(-np.clip(odds, -30, 30)))


def fit_tp_scores(e: dict[str, np.ndarray], p_miss: np.ndarray, poor: np.ndarray | None = None
                  ) -> dict[str, object]:
    """``score_tp``, ``score_miss_slope``, ``score_poor_fit`` and ``score_track_share`` from
    the TP scores ``e["score"]``, the stationary miss rate of each TP's object and the
    probability that its box is in the poor-fit regime (``poor``): least squares of the
    score on both (E[score | error] = mean + slope m + shift P(poor | error)), then the
    std of what is left and its per-track share."""
    scores = e["score"]
    if len(scores) < 3:
        return {"score_tp": (float(scores.mean()) if len(scores) else 0.0, 0.0)}
    poor = np.zeros(len(scores)) if poor is None else poor
    columns = [c for c in (p_miss, poor) if np.std(c) > 1e-6]
    coef = (np.linalg.lstsq(np.column_stack([np.ones(len(scores))] + columns), scores,
                            rcond=None)[0][1:] if columns else [])
    coef = iter(float(np.clip(c, -100.0, 100.0)) for c in coef)
    slope = next(coef) if np.std(p_miss) > 1e-6 else 0.0
    shift = next(coef) if np.std(poor) > 1e-6 else 0.0
    resid = scores - slope * p_miss - shift * poor
    mean, total = float(resid.mean()), float(resid.var())
    key = e["seq"] * (1 << 21) + e["track"]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    track_mean = np.bincount(inverse, resid) / counts
    many = counts[inverse] > 1  # a track seen once says nothing about its spread
    within = (float(np.sum((resid[many] - track_mean[inverse[many]]) ** 2))
              / max(int(many.sum()) - int((counts > 1).sum()), 1))
    share = float(np.clip(1.0 - within / total, 0.0, 0.98)) if total > 0 else 0.0
    return {"score_tp": (mean, float(np.sqrt(total))), "score_miss_slope": slope,
            "score_poor_fit": shift, "score_track_share": share}


PILE_UP = (0.0005, 1e-4)  # share of TPs at one normalised shift, relative width of "at"


def fit_shift_limit(m: Matches) -> float:
    """The centre-error limit: the normalised shift (along the labelled box's length and
    width, as a share of its half length and half width) at which at least ``PILE_UP[0]``
    of the TPs pile up within ``PILE_UP[1]`` (relative), searched in the top 2 % of shifts
    (above it lie FPs that overlap a label enough to count as its TP); 10 (no limit) when
    nothing piles up."""
    rows, dets = m.tp_pairs()
    if len(rows) < 100:
        return 10.0
    lab, shift = m.boxes[rows], m.det_boxes[dets, :2] - m.boxes[rows, :2]
    c, s = np.cos(lab[:, 6]), np.sin(lab[:, 6])
    along = np.abs(shift[:, 0] * c + shift[:, 1] * s) / (lab[:, 3] / 2)
    across = np.abs(-shift[:, 0] * s + shift[:, 1] * c) / (lab[:, 4] / 2)
    worst = np.sort(np.concatenate([along, across]))
    top = worst[int(0.98 * len(worst)):]
    upper = np.searchsorted(worst, top * (1.0 + PILE_UP[1]), side="right")
    lower = np.searchsorted(worst, top * (1.0 - PILE_UP[1]), side="left")
    count = upper - lower
    best = int(np.argmax(count))
    if count[best] < max(5, PILE_UP[0] * len(rows)):
        return 10.0
    return float(np.clip(worst[upper[best] - 1], 0.1, 10.0))


def fit_fp_scores(tp_scores: np.ndarray, fp_scores: np.ndarray, ghosts: float,
                  fp_rate: float, iterations: int = 200) -> dict[str, object]:
    """``score_fp``, ``score_confident`` and ``ghost_confident_share``: a two-component
    normal mixture fitted to the FP scores by EM, one component started on the FPs below
    the midpoint of the FP and TP median scores (ordinary FPs), the other on those above it
    (confident ghosts); every confident FP is a ghost, so the ghosts' confident share is the
    component's weight times FP/frame over ghosts. With fewer than two FPs on either side,
    or where the second component does not pay for its parameters (AIC: the confident
    ghosts overlap the ordinary FPs' upper tail, so the gain is small even where they are
    real, 7.6 on a replay of the Car preset), there is none."""
    if not len(fp_scores):
        return {"score_fp": (0.0, 0.0), "score_confident": (0.0, 1.0),
                "ghost_confident_share": 0.0}
    plain = (float(fp_scores.mean()), float(fp_scores.std()))
    cut = 0.5 * (np.median(fp_scores) + np.median(tp_scores)) if len(tp_scores) else np.inf
    high = fp_scores > cut
    if ghosts <= 0 or high.sum() < 2 or (~high).sum() < 2:
        return {"score_fp": plain, "score_confident": (float(np.median(tp_scores))
                                                       if len(tp_scores) else 0.0, 1.0),
                "ghost_confident_share": 0.0}
    mean = np.array([fp_scores[~high].mean(), fp_scores[high].mean()])
    std = np.array([fp_scores[~high].std(), fp_scores[high].std()]) + 1e-3
    weight = np.array([1.0 - high.mean(), high.mean()])
    for _ in range(iterations):
        dens = weight * np.exp(-0.5 * ((fp_scores[:, None] - mean) / std) ** 2) / std
        resp = dens / np.maximum(dens.sum(axis=1, keepdims=True), 1e-300)
        weight = resp.mean(axis=0)
        mean = (resp * fp_scores[:, None]).sum(axis=0) / resp.sum(axis=0)
        std = np.sqrt((resp * (fp_scores[:, None] - mean) ** 2).sum(axis=0)
                      / resp.sum(axis=0)) + 1e-3
    dens = weight * np.exp(-0.5 * ((fp_scores[:, None] - mean) / std) ** 2) / std
    two = float(np.sum(np.log(np.maximum(dens.sum(axis=1), 1e-300))))
    one = float(np.sum(-0.5 * ((fp_scores - plain[0]) / (plain[1] + 1e-3)) ** 2
                       - np.log(plain[1] + 1e-3)))
    if two - one < 3.0 or mean[1] <= mean[0]:
        # AIC: three more parameters must buy more than 3 in log-likelihood; else one law
        return {"score_fp": plain, "score_confident": (float(np.median(tp_scores)), 1.0),
                "ghost_confident_share": 0.0}
    return {"score_fp": (float(mean[0]), float(std[0])),
            "score_confident": (float(mean[1]), float(std[1])),
            "ghost_confident_share": float(np.clip(weight[1] * fp_rate / ghosts, 0.0, 1.0))}


TRACK_STD_GRID = np.arange(0.0, 4.01, 0.25)
TRACK_ROUNDS = 3
# A fine even grid of the standard normal offset: a long track's likelihood is too sharp in
# its offset for a few Gauss-Hermite nodes (15 of them bias the std low by a fifth).
_NODES = np.linspace(-5.0, 5.0, 81)
_WEIGHTS = np.exp(-0.5 * _NODES**2)


def fit_track_std(m: Matches, logit: np.ndarray, rho: tuple[float, float]
                  ) -> tuple[float, np.ndarray]:
    """Maximum-likelihood std of a per-track offset of the detection log-odds, and each
    label row's posterior mean offset (standard units).

    ``logit`` is the population's log-odds of each label row; at std s a track's own are
    ``track_scale(s) * logit + s z``, z standard normal per track, integrated out by
    quadrature on a fine grid over the miss chain's likelihood of each track's frames
    (stickiness ``rho``). The grid is :data:`TRACK_STD_GRID`.
    """
    i, j = lag_pairs(m.seq, m.track, m.frame, 1)
    missed = m.det < 0
    _, group = np.unique(m.seq * (1 << 21) + m.track, return_inverse=True)
    prev, has_prev = np.zeros(len(missed), bool), np.zeros(len(missed), bool)
    prev[j], has_prev[j] = missed[i], True
    fits = [track_loglik(missed, prev, has_prev, group, logit, rho, s) for s in TRACK_STD_GRID]
    best = int(np.argmax([f[0] for f in fits]))
    return float(TRACK_STD_GRID[best]), fits[best][1][group]


def track_loglik(missed: np.ndarray, prev: np.ndarray, has_prev: np.ndarray, group: np.ndarray,
                 logit: np.ndarray, rho: tuple[float, float], s: float
                 ) -> tuple[float, np.ndarray]:
    """Log-likelihood of every track's misses at track std ``s`` (offset integrated out) and
    each track's posterior mean offset (see :func:`fit_track_std`)."""
    per_node = []
    for z in _NODES:
        pm = 1.0 / (1.0 + np.exp(np.clip(track_scale(s) * logit + s * z, -30, 30)))
        q = np.clip(np.where(has_prev, miss_probability(pm, rho, prev), pm), 1e-9, 1 - 1e-9)
        per_node.append(np.bincount(group, np.where(missed, np.log(q), np.log1p(-q))))
    ll = np.stack(per_node, axis=1) + np.log(_WEIGHTS / _WEIGHTS.sum())
    top = ll.max(axis=1, keepdims=True)
    post = np.exp(ll - top)
    return (float(np.sum(top[:, 0] + np.log(post.sum(axis=1)))),
            (post * _NODES).sum(axis=1) / post.sum(axis=1))


def _ghost_jitter(m: Matches) -> float:
    """Per-axis std of a persistent FP's centre: its frame-to-frame steps / sqrt(2)."""
    from flowmot.boxes import iou3d

    steps = []
    fp = np.flatnonzero(~m.det_tp & m.fp_prev)
    for k in fp[:2000]:  # a sample is plenty for one std
        prev = np.flatnonzero((m.det_seq == m.det_seq[k]) & (m.det_frame == m.det_frame[k] - 1)
                              & ~m.det_tp)
        if len(prev):
            best = prev[np.argmax(iou3d(m.det_boxes[k:k + 1], m.det_boxes[prev])[0])]
            steps.append(m.det_boxes[k, :2] - m.det_boxes[best, :2])
    if not steps:
        return 0.0
    return float(np.clip(np.std(np.asarray(steps)) / np.sqrt(2.0), 0.0, 5.0))



def fit_model(matches: dict[str, Matches], name: str) -> DetectorModel:
    """A :class:`DetectorModel` named ``name``, one fitted category per entry of ``matches``."""
    return DetectorModel(name, {c: fit_category(m) for c, m in matches.items()})
