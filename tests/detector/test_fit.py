"""fit-detector recovers the parameters a replayed root was made with."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flowmot.detector import GroundTruthFrame
from flowmot.detector.fit import fit_category
from flowmot.detector.model import N_RANGE
from flowmot.detector.stateful import StatefulDetector, detection_probability, range_bin
from flowmot.detector.stats import SequenceBoxes, match

from .conftest import lane_tracks, model_of, simple_model


def _replayed(model, n_tracks=20, n_frames=800, seed=0) -> SequenceBoxes:
    frame, track, boxes = lane_tracks(n_tracks, n_frames, seed)
    occluded = (track % 3).astype(np.int64)
    det = StatefulDetector(model_of(model), seed=seed)
    d_frame, d_boxes, d_score = [], [], []
    for f in range(n_frames):
        sel = frame == f
        out = det.detect(GroundTruthFrame(boxes[sel], ["Car"] * int(sel.sum()), track[sel],
                                          occluded=occluded[sel]))
        d_frame.append(np.full(len(out), f))
        d_boxes.append(out.boxes)
        d_score.append(out.scores)
    return SequenceBoxes(n_frames, frame, track, boxes, occluded, np.zeros(len(frame), np.int64),
                         np.concatenate(d_frame), np.concatenate(d_boxes),
                         np.concatenate(d_score))


def test_fit_recovers_the_model_parameters():
    truth = simple_model(logit_range=(3.0, 3.0, 2.5, 2.0, 1.5, 1.0, 0.0),
                         miss_stickiness=(0.4, 0.8), ghost_jitter=0.05)
    seq = _replayed(truth, n_frames=2400)  # the ghosts' survival sets the FP rate's error
    fit = fit_category(match([seq]))
    rng = np.hypot(seq.label_boxes[:, 0], seq.label_boxes[:, 1])
    p_true = detection_probability(truth, rng, seq.occluded, seq.truncated)
    p_fit = detection_probability(fit, rng, seq.occluded, seq.truncated)
    bins = range_bin(rng)
    for b in np.unique(bins):  # the recall each implies per range bin (issue: +/- 0.05)
        assert p_fit[bins == b].mean() == pytest.approx(p_true[bins == b].mean(), abs=0.05)
    rho_true = np.asarray(truth.miss_stickiness)
    assert np.abs(np.asarray(fit.miss_stickiness).mean() - rho_true.mean()) < 0.1
    for key in ("phi_radial", "phi_lateral"):
        assert getattr(fit, key) == pytest.approx(getattr(truth, key), abs=0.06)
    filled = [b for b in range(N_RANGE) if np.sum((rng >= 10 * b) & (rng < 10 * b + 10)) > 500]
    for b in filled[:4]:
        assert fit.sigma_radial[b] == pytest.approx(truth.sigma_radial[b], rel=0.15)
        # FPs that happen to overlap a label by IoU >= 0.25 count as TPs with large errors
        assert fit.sigma_lateral[b] == pytest.approx(truth.sigma_lateral[b], rel=0.25)
    rate = truth.fp_transient_rate + truth.ghost_birth_rate / (1 - truth.ghost_survival)
    fit_rate = fit.fp_transient_rate + fit.ghost_birth_rate / max(1 - fit.ghost_survival, 1e-9)
    assert fit_rate == pytest.approx(rate, rel=0.1)
    assert fit.ghost_survival == pytest.approx(truth.ghost_survival, abs=0.08)
    assert fit.score_tp[0] == pytest.approx(truth.score_tp[0], abs=0.2)
    assert fit.score_fp[0] == pytest.approx(truth.score_fp[0], abs=0.2)
    total_size = np.hypot(truth.size_bias_std, truth.size_noise_std)
    assert np.hypot(fit.size_bias_std, fit.size_noise_std) == pytest.approx(total_size, rel=0.2)


def test_fit_recovers_heading_memory_flips_slow_errors_and_the_poor_fit_regime():
    truth = simple_model(logit_range=(4.0,) * N_RANGE, yaw_phi=0.5, flip_prob=0.05,
                         flip_stickiness=0.6, slow_share=0.4, phi_slow=0.96, phi_radial=0.5,
                         phi_lateral=0.4, tail_share=0.1, tail_scale=2.5, tail_stickiness=0.5,
                         fp_transient_rate=0.2, ghost_birth_rate=0.02)
    fit = fit_category(match([_replayed(truth, n_tracks=20, n_frames=600)]))
    assert fit.yaw_phi == pytest.approx(0.5, abs=0.1)
    assert fit.flip_stickiness == pytest.approx(0.6, abs=0.15)
    assert fit.slow_share == pytest.approx(0.4, abs=0.12)
    assert fit.phi_radial == pytest.approx(0.5, abs=0.15)
    assert fit.tail_share == 0.1 and fit.tail_scale == pytest.approx(2.5, abs=0.4)
    assert fit.tail_stickiness == pytest.approx(0.5, abs=0.2)
    off = fit_category(match([_replayed(simple_model(fp_transient_rate=0.2), n_tracks=20,
                                        n_frames=300)]))
    assert off.slow_share < 0.12 and off.yaw_phi < 0.1 and off.tail_scale < 1.4


def test_fit_recovers_the_score_model():
    # occlusion 0-2 by track: miss rates of about 0.05 / 0.27 / 0.5, so the slope is seen
    truth = simple_model(logit_range=(3.0,) * N_RANGE, logit_occlusion=(0.0, -2.0, -3.0, -3.0),
                         score_tp=(9.0, 2.0), score_track_share=0.6, score_miss_slope=-6.0,
                         fp_transient_rate=0.2, ghost_birth_rate=0.0)
    # 40 tracks an occlusion level: the per-track score levels blur the slope with fewer
    fit = fit_category(match([_replayed(truth, n_tracks=120, n_frames=200)]))
    assert fit.score_miss_slope == pytest.approx(-6.0, abs=1.5)
    assert fit.score_tp[0] == pytest.approx(9.0, abs=0.4)
    assert fit.score_tp[1] == pytest.approx(2.0, rel=0.15)
    assert fit.score_track_share == pytest.approx(0.6, abs=0.15)
    off = fit_category(match([_replayed(simple_model(fp_transient_rate=0.2), n_tracks=20,
                                        n_frames=300)]))
    assert off.score_track_share < 0.1 and abs(off.score_miss_slope) < 2.0


def test_fit_finds_the_centre_error_limit():
    # errors of 3x the std in the poor-fit regime: many pass half the box's width
    truth = simple_model(logit_range=(4.0,) * N_RANGE, sigma_lateral=(0.3,) * N_RANGE,
                         tail_share=0.1, tail_scale=3.0, shift_limit=0.5,
                         fp_transient_rate=0.2, ghost_birth_rate=0.0)
    assert fit_category(match([_replayed(truth, n_tracks=20, n_frames=300)])).shift_limit == (
        pytest.approx(0.5, abs=0.01))
    free = replace(truth, shift_limit=10.0)
    assert fit_category(match([_replayed(free, n_tracks=20, n_frames=300)])).shift_limit == 10.0


def test_fit_recovers_track_detectability_and_the_confident_ghosts():
    # tracks of one visibility whose own log-odds spread by 1.5; a third of the ghosts scored
    # N(5, 0.7), the rest N(1.5, 2.5)
    truth = simple_model(logit_range=(1.5,) * N_RANGE, logit_occlusion=(0.0,) * 4,
                         miss_stickiness=(0.3, 0.3), logit_track_std=1.5,
                         ghost_confident_share=0.35, score_confident=(5.0, 0.7),
                         fp_transient_rate=0.3, ghost_birth_rate=0.3)
    # many tracks: with few a range bin and occlusion level, their fixed log-odds would
    # take up the tracks' spread
    fit = fit_category(match([_replayed(truth, n_tracks=150, n_frames=160)]))
    assert fit.logit_track_std == pytest.approx(1.5, abs=0.4)
    assert fit.logit_range[2] == pytest.approx(1.5, abs=0.5)
    # the ghosts' laws from more frames: 48 ghosts are born in 160, too few for their share
    ghosts = fit_category(match([_replayed(truth, n_tracks=150, n_frames=400)]))
    assert ghosts.score_confident[0] == pytest.approx(5.0, abs=0.4)
    assert ghosts.score_fp[0] == pytest.approx(1.5, abs=0.4)
    assert ghosts.ghost_confident_share == pytest.approx(0.35, abs=0.12)
    plain = fit_category(match([_replayed(replace(truth, logit_track_std=0.0,
                                                  ghost_confident_share=0.0),
                                          n_tracks=150, n_frames=160)]))
    assert plain.logit_track_std <= 0.25 and plain.ghost_confident_share < 0.1


def test_fit_recovers_the_poor_fit_score_shift():
    # boxes in the poor-fit regime (3x the errors, a tenth of the frames) score 3 lower
    truth = simple_model(logit_range=(4.0,) * N_RANGE, tail_share=0.1, tail_scale=3.0,
                         tail_stickiness=0.5, score_poor_fit=-3.0, fp_transient_rate=0.2,
                         ghost_birth_rate=0.0)
    fit = fit_category(match([_replayed(truth, n_tracks=20, n_frames=400)]))
    assert fit.score_poor_fit == pytest.approx(-3.0, abs=0.8)
    assert fit.score_tp[0] == pytest.approx(8.0, abs=0.3)
    off = fit_category(match([_replayed(replace(truth, score_poor_fit=0.0), n_tracks=20,
                                        n_frames=400)]))
    assert abs(off.score_poor_fit) < 0.8
