"""The stateful detector's processes against their analytic values, measured directly."""

from __future__ import annotations

import numpy as np
import pytest

from flowmot.detector import DEFAULT_DETECTOR, DETECTORS, GroundTruthFrame, make_detector
from flowmot.detector.model import N_RANGE
from flowmot.detector.stateful import StatefulDetector

from .conftest import lane_tracks, model_of, simple_model


def _run(model, n_tracks=8, n_frames=600, seed=0, poses=None):
    frame, track, boxes = lane_tracks(n_tracks, n_frames)
    det = StatefulDetector(model_of(model), seed=seed)
    outs = []
    for f in range(n_frames):
        sel = frame == f
        pose = None if poses is None else poses[f]
        outs.append(det.detect(GroundTruthFrame(boxes[sel], ["Car"] * int(sel.sum()), track[sel],
                                                pose_world_lidar=pose)))
    return frame, track, boxes, outs


def test_same_seed_same_detections_other_seed_others():
    model = simple_model()
    a = _run(model, n_frames=30, seed=3)[3]
    b = _run(model, n_frames=30, seed=3)[3]
    c = _run(model, n_frames=30, seed=4)[3]
    assert all(np.array_equal(x.boxes, y.boxes) and np.array_equal(x.scores, y.scores)
               for x, y in zip(a, b, strict=True))
    assert not all(len(x) == len(y) and np.array_equal(x.boxes, y.boxes)
                   for x, y in zip(a, c, strict=True))


def test_a_category_detects_the_same_with_or_without_the_others():
    """Each category has its own random stream: the pedestrians of a Car + Pedestrian model
    are those of a Pedestrian-only model, and the cars those of a Car-only model, although
    the other category's draws (its own tracks, false positives) come between them."""
    from flowmot.detector.model import DetectorModel

    frame, track, boxes = lane_tracks(8, 40)
    categories = np.where(track % 2, "Pedestrian", "Car")
    car, ped = simple_model(), simple_model(score_tp=(4.0, 1.0), fp_transient_rate=2.0)
    detectors = {"both": StatefulDetector(DetectorModel("m", {"Car": car, "Pedestrian": ped}), 5),
                 "Car": StatefulDetector(DetectorModel("m", {"Car": car}), 5),
                 "Pedestrian": StatefulDetector(DetectorModel("m", {"Pedestrian": ped}), 5)}
    for f in range(40):
        sel = frame == f
        gt = GroundTruthFrame(boxes[sel], list(categories[sel]), track[sel])
        out = {name: d.detect(gt) for name, d in detectors.items()}
        both_cats = np.array(out["both"].categories)
        for name in ("Car", "Pedestrian"):
            mine = both_cats == name
            assert mine.any()
            assert np.array_equal(out["both"].boxes[mine], out[name].boxes)
            assert np.array_equal(out["both"].scores[mine], out[name].scores)
    other_seed = StatefulDetector(DetectorModel("m", {"Pedestrian": ped}), 6)
    first = frame == 0
    gt = GroundTruthFrame(boxes[first], list(categories[first]), track[first])
    fresh = StatefulDetector(DetectorModel("m", {"Pedestrian": ped}), 5).detect(gt)
    assert not np.array_equal(other_seed.detect(gt).scores, fresh.scores)


def test_box_error_is_ar1_with_the_model_phi_and_std():
    model = simple_model(logit_range=(30.0,) * N_RANGE, fp_transient_rate=0.0,
                         ghost_birth_rate=0.0, phi_radial=0.8, phi_lateral=0.3)
    frame, track, boxes, outs = _run(model)
    err = _errors(frame, boxes, outs)
    for k, (phi, sigma) in enumerate(((0.8, 0.15), (0.3, 0.08))):
        e = err[..., k]
        assert np.nanstd(e) == pytest.approx(sigma, rel=0.08)
        lag1 = np.corrcoef(e[1:].ravel(), e[:-1].ravel())[0, 1]
        assert lag1 == pytest.approx(phi, abs=0.05)


def _errors(frame, boxes, outs, n_tracks=8):
    """(frames, tracks, 3) radial / lateral / heading error of every TP (NaN where missed)."""
    err = np.full((len(outs), n_tracks, 3), np.nan)
    for f, out in enumerate(outs):
        truth = boxes[frame == f][out.track_ids]
        r = np.hypot(truth[:, 0], truth[:, 1])
        ux, uy = truth[:, 0] / r, truth[:, 1] / r
        d = out.boxes[:, :2] - truth[:, :2]
        err[f, out.track_ids, 0] = d[:, 0] * ux + d[:, 1] * uy
        err[f, out.track_ids, 1] = -d[:, 0] * uy + d[:, 1] * ux
        err[f, out.track_ids, 2] = out.boxes[:, 6] - truth[:, 6]
    return err


def _lag_corr(e: np.ndarray, lag: int) -> float:
    a, b = e[lag:].ravel(), e[:-lag].ravel()
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def test_slow_memory_heading_memory_and_the_poor_fit_regime_have_their_analytic_laws():
    w, phi_slow, phi, yaw_phi = 0.4, 0.95, 0.5, 0.6
    p_tail, scale, rho = 0.1, 2.5, 0.5
    model = simple_model(logit_range=(30.0,) * N_RANGE, fp_transient_rate=0.0,
                         ghost_birth_rate=0.0, phi_radial=phi, phi_lateral=phi, slow_share=w,
                         phi_slow=phi_slow, yaw_phi=yaw_phi, tail_share=p_tail,
                         tail_scale=scale, tail_stickiness=rho)
    frame, track, boxes, outs = _run(model, n_frames=3000)
    err = _errors(frame, boxes, outs)
    good = model.good_fit_scale
    mean_s = p_tail * scale + (1 - p_tail) * good
    for lag in (1, 5, 10):
        kept = mean_s**2 + (1 - mean_s**2) * rho**lag  # E[s_t s_t+lag], E[s^2] = 1
        expected = kept * (w * phi_slow**lag + (1 - w) * phi**lag)
        assert _lag_corr(err[..., 0], lag) == pytest.approx(expected, abs=0.05), lag
        assert _lag_corr(err[..., 2], lag) == pytest.approx(kept * yaw_phi**lag, abs=0.05), lag
    z = err[..., 0].ravel() / 0.15
    z = z[np.isfinite(z)]
    assert np.std(z) == pytest.approx(1.0, rel=0.1)  # the regime keeps the variance
    kurtosis = p_tail * scale**4 + (1 - p_tail) * good**4
    assert np.mean(z**4) / np.mean(z**2) ** 2 / 3 == pytest.approx(kurtosis, rel=0.15)


def test_confident_ghosts_are_scored_by_their_own_law():
    quiet = dict(logit_range=(-30.0,) * N_RANGE, fp_transient_rate=0.0, ghost_birth_rate=0.5,
                 score_confident=(5.0, 0.5))
    scores = [np.concatenate([o.scores for o in _run(simple_model(**quiet, **extra),
                                                     n_frames=400)[3]])
              for extra in ({}, {"ghost_confident_share": 1.0})]
    assert np.mean(scores[0]) == pytest.approx(1.5, abs=0.3)  # score_fp
    assert np.mean(scores[1]) == pytest.approx(5.0, abs=0.2)  # score_confident
    assert np.std(scores[1]) == pytest.approx(0.5, abs=0.1)


def test_poor_fit_boxes_score_lower_by_the_shift():
    # a tenth of the frames in the regime: the mean score falls by a tenth of the shift, and
    # the frames with the largest errors (mostly the regime's) score about the shift lower
    model = simple_model(logit_range=(30.0,) * N_RANGE, tail_share=0.1, tail_scale=3.0,
                         score_poor_fit=-4.0, fp_transient_rate=0.0, ghost_birth_rate=0.0)
    frame, track, boxes, outs = _run(model, n_frames=1500)
    scores = np.concatenate([o.scores for o in outs])
    err = np.concatenate([np.hypot(*(o.boxes[:, :2] - boxes[frame == f][o.track_ids, :2]).T)
                          / np.hypot(0.15, 0.08) for f, o in enumerate(outs)])
    assert scores.mean() == pytest.approx(8.0 - 0.4, abs=0.1)
    assert scores[err > 4].mean() - scores[err < 1].mean() == pytest.approx(-4.0, abs=0.6)


def test_track_detectability_has_the_logistic_normal_laws():
    # no miss memory (rho 0): a track's hit rate is sigmoid(l + s z) for its own z, so over
    # tracks the rates spread as the logistic-normal (numerical integral) and average to it
    from scipy import integrate, stats

    from flowmot.detector.stateful import track_scale

    logit, s, n_tracks, n_frames = 1.0, 1.5, 240, 150
    model = simple_model(logit_range=(logit,) * N_RANGE, miss_stickiness=(0.0, 0.0),
                         fp_transient_rate=0.0, ghost_birth_rate=0.0, logit_track_std=s)
    _, _, _, outs = _run(model, n_tracks=n_tracks, n_frames=n_frames)
    found = np.zeros((n_frames, n_tracks), bool)
    for f, out in enumerate(outs):
        found[f, out.track_ids] = True
    rate = found.mean(axis=0)

    def moment(k):
        return integrate.quad(lambda z: stats.norm.pdf(z) / (1 + np.exp(-logit - s * z)) ** k,
                              -10, 10)[0]

    mean, var = moment(1), moment(2) - moment(1) ** 2
    binomial = (mean - moment(2)) / n_frames  # the frames' own spread around each rate
    assert rate.mean() == pytest.approx(mean, abs=0.04)
    assert rate.var() == pytest.approx(var + binomial, rel=0.35)
    # the probit approximation the calibration uses, against the integral
    flat = integrate.quad(lambda z: stats.norm.pdf(z) / (1 + np.exp(-2.0 * track_scale(s)
                                                                    - s * z)), -10, 10)[0]
    assert flat == pytest.approx(1 / (1 + np.exp(-2.0)), abs=0.01)


def test_miss_chain_has_the_stationary_rate_and_the_run_length_of_its_rho():
    m, rho = 0.2, 0.6  # sigmoid(logit) = 1 - m
    logit = float(np.log((1 - m) / m))
    model = simple_model(logit_range=(logit,) * N_RANGE, miss_stickiness=(rho, rho),
                         fp_transient_rate=0.0, ghost_birth_rate=0.0)
    frame, track, _, outs = _run(model, n_frames=1500)
    found = np.zeros((len(outs), 8), bool)
    for f, out in enumerate(outs):
        found[f, out.track_ids] = True
    assert 1 - found.mean() == pytest.approx(m, abs=0.015)
    runs = []
    for t in range(8):
        flags = np.concatenate([[False], ~found[:, t], [False]]).astype(int)
        edges = np.flatnonzero(np.diff(flags))
        runs += (edges[1::2] - edges[::2]).tolist()
    assert np.mean(runs) == pytest.approx(1 / ((1 - m) * (1 - rho)), rel=0.08)


def test_ghosts_live_geometric_lives_and_stay_put_in_the_world():
    birth, survival = 0.5, 0.75
    model = simple_model(fp_transient_rate=0.0, ghost_birth_rate=birth, ghost_survival=survival,
                         ghost_jitter=0.0, logit_range=(-30.0,) * N_RANGE)
    n = 2000
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = 0.5 * np.arange(n)  # ego drives 0.5 m a frame along x
    _, _, _, outs = _run(model, n_frames=n, poses=poses)
    counts = np.array([len(o) for o in outs])
    assert counts[100:].mean() == pytest.approx(birth / (1 - survival), rel=0.08)
    # in the world, a surviving ghost is exactly where it was: sensor x drops by 0.5 m
    moved = []
    for f in range(1, 200):
        prev, now = outs[f - 1].boxes, outs[f].boxes
        if len(prev) and len(now):
            d = np.abs(now[:, None, :2] - (prev[None, :, :2] - [0.5, 0.0])).sum(axis=2)
            moved.append(d.min(axis=1))
    assert np.mean(np.concatenate(moved) < 1e-9) > 0.5


def test_registry_has_the_stateful_default_and_the_iid_model():
    assert DETECTORS.entry(DEFAULT_DETECTOR).stateful
    assert DETECTORS.names(replays_labels=True) == (DEFAULT_DETECTOR,)
    assert "pointrcnn-iid" in DETECTORS.names(stateful=False)
    iid = make_detector("pointrcnn-iid", seed=0)
    out = iid.detect(GroundTruthFrame(np.array([[10, 0, -0.9, 4, 1.8, 1.6, 0.0]]), ["Car"],
                                      num_points=np.array([500])))
    assert len(out) >= 1


def test_objects_with_too_few_points_are_never_found():
    model = simple_model(logit_range=(30.0,) * N_RANGE, fp_transient_rate=0.0,
                         ghost_birth_rate=0.0)
    det = StatefulDetector(model_of(model), seed=0)
    boxes = np.array([[10, 0, -0.9, 4, 1.8, 1.6, 0.0], [20, 5, -0.9, 4, 1.8, 1.6, 0.0]])
    for _ in range(5):
        out = det.detect(GroundTruthFrame(boxes, ["Car", "Car"], np.array([7, 8]),
                                          np.array([4, 5])))
        assert out.track_ids.tolist() == [8]
