"""Derive the default preset ``pointrcnn-kitti`` from the published PointRCNN statistics.

The real detection files are not redistributable, only their statistics
(:data:`~flowmot.detector.reference.REFERENCE`) and the real labels. So the default model is
*calibrated*, not fitted: on the real train labels,

1. the detection log-odds per range bin and occlusion level are solved so the model's
   expected recall per range bin and per occlusion level equals the reference on exactly
   these labels (:func:`~flowmot.detector.fit.logistic_fit` with target counts), then
   scaled to a track's own log-odds by the per-track detectability (:data:`TRACK_STD`,
   not published); the truncation effect is not published and is a fixed prior
   (:data:`TRUNCATION_PRIOR`);
2. the centre-error stds start at the reference's per-range dx / dy stds, phi at the
   reference lag-1 values, half the size-error variance is per-track bias;
3. then a few rounds of replay (pooled over :data:`REPLAY_SEEDS`) -> ``detector-stats``
   adjust the miss chain's stickiness (mean miss run and share >= 3), the centre-error
   stds (dx / dy std per range), the size / z error scale (mean IoU), phi (lag-1) and the
   FP rates (FP/frame, persistence) until the replayed statistics sit on the reference; the
   share of confident ghosts is a prior set by the tracking check
   (:data:`CONFIDENT_GHOSTS`); the centre error is limited along the box's axes
   (:data:`SHIFT_LIMIT`, not published);
4. the TP scores fall with the object's miss rate (:data:`SCORE_MISS_SLOPE`, not
   published), their mean and std over the expected TPs kept at the reference's, and in
   the poor-fit regime (:data:`SCORE_POOR_FIT`, not published).

Run ``python -m flowmot.detector.calibrate ROOT`` (ROOT = the real train labels) to rewrite
``flowmot/detector/presets/pointrcnn-kitti.json``; docs/detector.md shows the result.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from flowmot.detector.data import read_labels, replayed_boxes, root_sequences
from flowmot.detector.fit import design, logistic_fit, split_logits
from flowmot.detector.model import (
    N_RANGE,
    RANGE_EDGES,
    CategoryModel,
    DetectorModel,
    write_model,
)
from flowmot.detector.reference import REFERENCE
from flowmot.detector.stateful import detection_probability, track_scale
from flowmot.detector.stats import ERROR_BINS, match, statistics

NAME = "pointrcnn-kitti"
# Log-odds of truncation 0-2 []: not published; strong enough that objects entering and
# leaving the camera's view (truncated) are missed there, at the ends of their tracks, as
# the real misses fall (tail share 0.16, head 0.28, 2.2 mid gaps per 100 frames).
TRUNCATION_PRIOR = (0.0, -4.0, -8.0)
# Centre-error limit along the box's axes [share of half length / width]: not published;
# PointRCNN's detections rarely sit near an object without matching it (0.6 % of its FPs
# lie within 2 m of a labelled car), so its box errors stop short of the IoU 0.25 boundary.
SHIFT_LIMIT = 0.6
# Fall of a TP's score per unit of its object's miss rate, in TP-score stds []: not
# published; objects that are hard to see score low, so their tracks rank below those of
# well-seen ones (that is what keeps the tracks of poorly seen objects, which the misses
# fragment, out of the best-MOTA operating point). Pedestrian: half as steep, set by the
# tracking check (6 seeds: sAMOTA 61.9 -> 65.8 for AB3DMOT, 62.7 -> 66.5 for FlowMOT, with
# PointRCNN's 66.7 / 66.5; the TP-over-FP score AUC 0.91 -> 0.96, PointRCNN's 0.94).
SCORE_MISS_SLOPE = {"Car": -5.0, "Pedestrian": -2.5, "Cyclist": -5.0}
# Share of ghosts scored like TPs []: set by the tracking check (FP after tracking with
# AB3DMOT: 715 / 11 / 40 with the real detections), not by a detection statistic; the FP
# share scoring above the TP median then comes out within its tolerance.
CONFIDENT_GHOSTS = {"Car": 0.08, "Pedestrian": 0.0, "Cyclist": 0.065}
# Per-track detectability: std of each track's offset of the detection log-odds []: not
# published; the tracking check sets it (Car, seed 0: sAMOTA 81.0 -> 86.0 and AB3DMOT FRAG
# 81 -> 39 at 1.5 with the confident ghosts below): misses gather on hard-to-see objects
# instead of interrupting every track, as the real misses end tracks rather than cut them.
# Pedestrian and Cyclist (1,346 and 529 labels) keep none: with 2.0 their misses left the
# evaluated frames and MOTA rose 4 / 26 points above PointRCNN's.
TRACK_STD = {"Car": 2.0, "Pedestrian": 0.0, "Cyclist": 0.0}
# Scores of the confident ghosts, (mean offset, std) in TP-score stds from the reference's
# TP mean []: not published; they score like poorly seen objects, below most TPs, so they
# survive at the best-MOTA operating point (FP after tracking) without ranking above the
# well-seen tracks at every recall level of the sweep (sAMOTA).
# Pedestrian and Cyclist (None) score them like their TPs at miss rate 0: their few
# confident ghosts are what survives tracking at all (FP after tracking 11 / 40 with the
# real detections).
CONFIDENT_SCORE = {"Car": (-0.6, 0.4), "Pedestrian": None, "Cyclist": None}
# Shift of a TP's score in the poor-fit regime, in TP-score stds []: not published; a
# detector's confidence follows its box's fit, so the tracks of badly fitted boxes rank low
# (Car, seed 0: sAMOTA at IoU 0.7 62.2 -> 65.1 for AB3DMOT, 63.5 -> 68.6 for FlowMOT).
# Pedestrian: the same rule (6 seeds: FlowMOT minus AB3DMOT +0.75 -> -0.07 sAMOTA, PointRCNN's
# -0.23, each within a seed's spread of 2); Cyclist: not measured, none.
SCORE_POOR_FIT = {"Car": -0.8, "Pedestrian": -0.8, "Cyclist": 0.0}
GHOST_SURVIVAL = 0.8  # not published: ghosts live 5 frames on average
FP_RANGE = (3.0, 50.0)  # [m] not published
BIAS_SHARE = 0.8  # share of the size-error variance that is a per-track bias (Car: 0.87)
FLIP_STICKINESS = 0.5  # not published
TAIL = (0.1, 2.5)  # poor-fit regime: share, starting scale (the scale is tuned)
# The regime's stickiness: Car's long stretches of badly fitted boxes fragment tracks at
# IoU 0.7 less, and short ones put FlowMOT's detection box ahead of the Kalman box there;
# the tracking check on seeds 3-5 (not the check's 0-2) sets it: AB3DMOT / FlowMOT FRAG at
# IoU 0.7 440 / 469 at 0.6, 349 / 317 at 0.75, 193 / 165 at 0.9 (PointRCNN 293 / 333),
# 10, 12 and 7 of the 16 Car targets. Pedestrian and Cyclist: not measured, 0.6.
TAIL_STICKINESS = {"Car": 0.75, "Pedestrian": 0.6, "Cyclist": 0.6}
SLOW = (0.35, 0.96)  # slow centre-error share and lag-1 (Car's lag-10 memory)
# Starting std of the box centre's height error [m], which the replay rounds scale with the
# size errors (mean IoU): not published. Pedestrian: none, its IoU loss is all in the
# per-track size error, which persists (PointRCNN's height-error lag-1 0.82); a height that
# jumps each frame breaks FlowMOT's tracks, which take the detection's box (tracking check,
# 6 seeds: FlowMOT FRAG 24 -> 11, MOTA 56.5 -> 63.4, PointRCNN's 10 and 63.3).
Z_STD = {"Car": 0.08, "Pedestrian": 0.0, "Cyclist": 0.08}
# Replays pooled per round of step 3 (their seeds): with per-track detectability a single
# replay's recall per range bin is the draw of the few tracks in the bin (Pedestrian: a
# handful beyond 30 m), so the rounds chase it; Car's 17,750 labels need one.
REPLAY_SEEDS = {"Car": (0,), "Pedestrian": tuple(range(8)), "Cyclist": tuple(range(8))}


def _labels(root: str, category: str, split: str):
    rng, occ, trunc = [], [], []
    for seq in root_sequences(root, split):
        sequence, rows = read_labels(root, seq)
        labels = rows.of_types(category)
        boxes = labels.boxes_lidar(sequence.calib)
        rng.append(np.hypot(boxes[:, 0], boxes[:, 1]))
        occ.append(labels.occluded)
        trunc.append(labels.truncated)
    return np.concatenate(rng), np.concatenate(occ), np.concatenate(trunc)


def _error_bin(range_bin_index: int) -> str:
    """The reference's error bin (0-20, 20-40, 40-80 m) that a model range bin falls in."""
    lo = RANGE_EDGES[range_bin_index]
    return next(f"{a:.0f}-{b:.0f}" for a, b in ERROR_BINS if a <= lo < b or b == ERROR_BINS[-1][1])


def _per_bin(stats: dict, key: str) -> tuple[float, ...]:
    """A per-error-bin std (dx or dy) spread over the model's range bins."""
    return tuple(float(stats["error_std_by_range"][_error_bin(b)][key]) for b in range(N_RANGE))


def _fast_phi(lag1: float) -> float:
    """The fast AR(1)'s lag-1 that, with the slow component, gives ``lag1`` overall."""
    return float(np.clip((lag1 - SLOW[0] * SLOW[1]) / (1.0 - SLOW[0]), 0.0, 0.97))


def initial_category(root: str, category: str, split: str = "train") -> CategoryModel:
    """Steps 1-2 of the module doc: the model before the replay rounds."""
    ref = REFERENCE[category]
    rng, occ, trunc = _labels(root, category, split)
    x = design(rng, occ, trunc)[:, :N_RANGE + 3]
    bins = x[:, :N_RANGE].argmax(axis=1)
    counts = []
    for b in range(N_RANGE):
        r = ref["recall_by_range"][b]
        counts.append((ref["recall"] if r is None else r) * np.sum(bins == b))
    for o in (1, 2, 3):
        r = ref["recall_by_occlusion"][o]
        counts.append((ref["recall"] if r is None else r) * np.sum(occ == o))
    # the counts are population averages over tracks; a track's own log-odds are about
    # track_scale(std) times the population's (the logistic-normal's probit approximation)
    k = track_scale(TRACK_STD[category])
    offset = np.asarray(TRUNCATION_PRIOR)[np.clip(trunc, 0, 2)] / k
    w = k * logistic_fit(x, counts=np.asarray(counts), offset=offset)
    logit_r, logit_o, _ = split_logits(np.concatenate([w, [0.0, 0.0]]))
    logit_r = tuple(float(np.clip(v, -12, 12)) for v in logit_r)
    logit_o = tuple(float(np.clip(v, -12, 12)) for v in logit_o)

    sx, sy = _per_bin(ref, "dx"), _per_bin(ref, "dy")
    size_std = 0.06
    fp = ref["fp_per_frame"]
    ghosts = ref["fp_persistence"] * fp / GHOST_SURVIVAL
    return CategoryModel(
        logit_range=logit_r, logit_occlusion=logit_o, logit_truncation=TRUNCATION_PRIOR,
        miss_stickiness=(0.5, 0.5), sigma_radial=sx, sigma_lateral=sy,
        phi_radial=_fast_phi(ref["lag1"]["dx"]), phi_lateral=_fast_phi(ref["lag1"]["dy"]),
        size_bias_std=size_std * np.sqrt(BIAS_SHARE),
        size_noise_std=size_std * np.sqrt(1 - BIAS_SHARE),
        phi_size=float(np.clip((ref["lag1"]["dl"] - BIAS_SHARE) / (1 - BIAS_SHARE), 0, 0.98)),
        z_std=Z_STD[category], yaw_std=ref["error_std"]["yaw"], flip_prob=ref["yaw_flips"],
        fp_transient_rate=fp - ghosts, ghost_birth_rate=ghosts * (1 - GHOST_SURVIVAL),
        ghost_survival=GHOST_SURVIVAL, ghost_jitter=0.1, fp_range=FP_RANGE,
        score_tp=tuple(ref["score_tp"]), score_fp=tuple(ref["score_fp"]),
        yaw_phi=ref["tracking"]["memory"]["lag1"]["yaw"], flip_stickiness=FLIP_STICKINESS,
        tail_share=TAIL[0], tail_scale=TAIL[1], tail_stickiness=TAIL_STICKINESS[category],
        slow_share=SLOW[0], phi_slow=SLOW[1], ghost_confident_share=CONFIDENT_GHOSTS[category],
        shift_limit=SHIFT_LIMIT, logit_track_std=TRACK_STD[category],
        score_confident=_confident_score(category),
    )


def _confident_score(category: str) -> tuple[float, float]:
    """The confident ghosts' score law from :data:`CONFIDENT_SCORE` (the reference's TP law
    where None; :func:`score_by_visibility` then moves it with the TPs')."""
    mean, std = REFERENCE[category]["score_tp"]
    law = CONFIDENT_SCORE[category]
    return (mean, std) if law is None else (mean + law[0] * std, law[1] * std)


def refine_tracking(model: CategoryModel, stats: dict, ref: dict) -> CategoryModel:
    """Nudge the tracking-relevant parameters toward the reference: heading memory (its
    lag-1), the poor-fit regime's scale (the TP IoU spread, median minus p10; the mean IoU
    sets the level), the slow error share (the mean of the radial and lateral lag-10
    autocorrelations, where measured)."""
    got, want = stats["tracking"], ref["tracking"]
    yaw_gap = want["memory"]["lag1"]["yaw"] - (got["memory"]["lag1"]["yaw"] or 0.0)
    spread_gap = ((want["tp_iou"]["median"] - want["tp_iou"]["p10"])
                  - (got["tp_iou"]["median"] - got["tp_iou"]["p10"]))
    limit = float(np.sqrt(0.9 / model.tail_share)) if model.tail_share else 1.0
    scale = float(np.clip(model.tail_scale * np.exp(3.0 * spread_gap), 1.0, limit))
    slow = model.slow_share
    if "radial" in want["memory"] and None not in (got["memory"]["radial"][-1],
                                                    got["memory"]["lateral"][-1]):
        gap = np.mean([want["memory"][k][-1] - got["memory"][k][-1]
                       for k in ("radial", "lateral")])
        lateral_over = stats["lag1"]["dy"] - ref["lag1"]["dy"]  # slow memory raises lag 1 too
        if lateral_over > 0.03:
            gap = min(gap, -lateral_over)
        slow = float(np.clip(slow + 0.5 * gap, 0.0, 0.9))
    return replace(model, yaw_phi=_nudge(model.yaw_phi, yaw_gap), tail_scale=scale,
                   slow_share=slow,
                   logit_range=_recall_nudge(model.logit_range, stats["recall_by_range"],
                                             ref["recall_by_range"]))


def _recall_nudge(logits: tuple[float, ...], got: list, want: list) -> tuple[float, ...]:
    """Log-odds per range bin moved by the recall gap (TPs that large errors push below IoU
    0.25 are misses the first step's expected recall does not see)."""
    out = []
    for logit, g, w in zip(logits, got, want, strict=True):
        if g is None or w is None:
            out.append(logit)
            continue
        step = (w - g) / max(g * (1.0 - g), 0.05)
        out.append(float(np.clip(logit + 0.7 * np.clip(step, -1.0, 1.0), -12.0, 12.0)))
    return tuple(out)


def refine(root: str, category: str, model: CategoryModel, split: str = "train",
           rounds: int = 6, verbose: bool = True) -> CategoryModel:
    """Step 3: replay, measure, nudge each parameter toward its reference statistic."""
    ref = REFERENCE[category]
    for k in range(rounds):
        full = DetectorModel(NAME, {category: model})
        stats = statistics(match([boxes for seed in REPLAY_SEEDS[category]
                                  for boxes in replayed_boxes(root, full, category, split, seed)]))
        runs, lag = stats["miss_runs"]["mean"], stats["lag1"]
        if verbose:
            print(f"{category} round {k}: recall {stats['recall']:.3f} runs {runs:.2f} "
                  f"iou {stats['mean_iou']:.3f} lag1 {lag['dx']:.2f}/{lag['dy']:.2f}/"
                  f"{lag['dl']:.2f} fp/frame {stats['fp_per_frame']:.2f} "
                  f"persistence {stats['fp_persistence']:.2f}", file=sys.stderr)
        # mean run ~ 1 / ((1 - m)(1 - rho)): move (1 - rho) by the ratio of the runs (half a
        # step in log: runs are noisy); too many long runs -> spread rho apart (flicker-like
        # misses of visible objects, long gaps of poorly visible ones)
        shrink = np.sqrt(runs / ref["miss_runs"]["mean"])
        spread = 0.5 * (stats["miss_runs"]["share_ge3"] - ref["miss_runs"]["share_ge3"])
        rho0, rho1 = model.miss_stickiness
        rho = (float(np.clip(1 - (1 - rho0) * shrink - spread, 0.0, 0.97)),
               float(np.clip(1 - (1 - rho1) * shrink + spread, 0.0, 0.97)))
        e = stats["error_std_by_range"]
        gain = {k: {a: (ref["error_std_by_range"][k][a] / e[k][a]) if e[k][a] else 1.0
                    for a in ("dx", "dy")} for k in e}
        sig_r = tuple(float(np.clip(v * gain[_error_bin(b)]["dx"], 0.0, 10.0))
                      for b, v in enumerate(model.sigma_radial))
        sig_l = tuple(float(np.clip(v * gain[_error_bin(b)]["dy"], 0.0, 10.0))
                      for b, v in enumerate(model.sigma_lateral))
        iou_gap = stats["mean_iou"] - ref["mean_iou"]
        fp_scale = ref["fp_per_frame"] / max(stats["fp_per_frame"], 1e-6)
        pers_ratio = ref["fp_persistence"] / max(stats["fp_persistence"], 1e-6)
        total = (model.fp_transient_rate + model.ghost_birth_rate / (1 - model.ghost_survival))
        ghosts = model.ghost_birth_rate / (1 - model.ghost_survival) * pers_ratio * fp_scale
        ghosts = min(ghosts, 0.95 * total * fp_scale)
        grow = float(np.exp(6.0 * iou_gap))  # IoU too high -> larger size and z errors
        model = replace(
            model, miss_stickiness=rho, sigma_radial=sig_r, sigma_lateral=sig_l,
            size_bias_std=float(np.clip(model.size_bias_std * grow, 0.0, 0.5)),
            size_noise_std=float(np.clip(model.size_noise_std * grow, 0.0, 0.5)),
            z_std=float(np.clip(model.z_std * grow, 0.0, 1.0)),
            phi_radial=_nudge(model.phi_radial, ref["lag1"]["dx"] - lag["dx"]),
            phi_lateral=_nudge(model.phi_lateral, ref["lag1"]["dy"] - lag["dy"]),
            phi_size=_nudge(model.phi_size, ref["lag1"]["dl"] - lag["dl"]),
            fp_transient_rate=max(total * fp_scale - ghosts, 0.0),
            ghost_birth_rate=ghosts * (1 - model.ghost_survival),
        )
        model = refine_tracking(model, stats, ref)
    return model


def _nudge(phi: float, gap: float | None) -> float:
    return float(np.clip(phi + (gap or 0.0), 0.0, 0.97))


def score_by_visibility(root: str, category: str, model: CategoryModel, split: str = "train"
                        ) -> CategoryModel:
    """TP scores that fall with the object's miss rate m (:data:`SCORE_MISS_SLOPE`), their
    mean and std over the TPs the model expects on these labels still the reference's:
    ``score_tp[0]`` is the mean at m = 0, ``score_tp[1]`` what the slope leaves of the std."""
    mean, std = REFERENCE[category]["score_tp"]
    rng, occ, trunc = _labels(root, category, split)
    nodes, weights = np.polynomial.hermite_e.hermegauss(15)
    # every label at each quadrature node of its track's detectability, weighted
    found = np.concatenate([detection_probability(model, rng, occ, trunc, np.full(
        len(rng), model.logit_track_std * z)) * w for z, w in zip(nodes, weights, strict=True)])
    miss = 1.0 - np.concatenate([detection_probability(model, rng, occ, trunc, np.full(
        len(rng), model.logit_track_std * z)) for z in nodes])
    m_mean = float(np.sum(found * miss) / np.sum(found))
    m_var = float(np.sum(found * (miss - m_mean) ** 2) / np.sum(found))
    slope = SCORE_MISS_SLOPE[category] * std
    rest = float(np.sqrt(max(std**2 - slope**2 * m_var, 0.25 * std**2)))
    poor = SCORE_POOR_FIT[category] * std  # the regime's frames, tail_share of them
    score_tp = (mean - slope * m_mean - model.tail_share * poor, rest)
    return replace(model, score_miss_slope=slope, score_poor_fit=poor, score_tp=score_tp,
                   score_confident=(score_tp if CONFIDENT_SCORE[category] is None
                                    else model.score_confident))


def calibrate(root: str, split: str = "train", rounds: int = 10) -> DetectorModel:
    """The default preset: every category calibrated on the real labels under ``root``."""
    return DetectorModel(NAME, {c: score_by_visibility(
        root, c, refine(root, c, initial_category(root, c, split), split, rounds), split)
        for c in REFERENCE})


if __name__ == "__main__":
    out = Path(__file__).with_name("presets") / f"{NAME}.json"
    out.parent.mkdir(exist_ok=True)
    write_model(out, calibrate(sys.argv[1]))
    print(f"wrote {out}")
