"""The default protocol reproduces AB3DMOT's script: hand-built artefacts, and a literal loop.

Expected values come from two independent places: arithmetic written out in
the test (what the script's passes must give), and ``script_reference``, a
slow object-by-object re-statement of the script's passes.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from flowmot.boxes import iou3d
from flowmot.errors import InputError
from flowmot.evaluate import CORRECTED, SCRIPT, FrameData, Protocol, SequenceData, flatten, sweep
from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.script_scores import ScriptScores, repeated_sums, track_sums
from flowmot.kitti import Calib, TrackingRows, default_calib
from tests.evaluate.builders import sequence
from tests.evaluate.kitti_files import as_results, four_cars, rows, write_case
from tests.evaluate.script_reference import plain_sum, script_evaluate


def mean_as_script(values: list[float]) -> float:
    return plain_sum(values) / float(len(values))


# ------------------------------------------------------------- the averaging artefact
def test_track_mean_lands_one_float_step_below_its_threshold():
    # 20 rows of 0.6: pass 0's mean (the threshold) is 0.5999999999999999; the next
    # pass re-averages 20 copies of it and lands one float step lower.
    a1 = mean_as_script([0.6] * 20)
    a2 = mean_as_script([a1] * 20)
    assert a2 == math.nextafter(a1, -math.inf) and mean_as_script([a2] * 20) == a2
    # object 0 tracked by id 1 (score 0.6), object 1 by id 2 (0.25, exact in binary)
    spec = [{"gt": [0, 1], "trk": [(1, 0.6, 0), (2, 0.25, 1)]} for _ in range(20)]
    data = flatten([sequence(spec)])
    script = sweep(data, 0.25)
    # 40 matches, N = 40: 19 levels at threshold a1 (track 1's score), 20 at 0.25
    assert script.thresholds == [a1] * 19 + [0.25] * 20
    # script: at a1 nothing is left (track 1 is a step under, track 2 below): sMOTA 0,
    # MOTA 0; at 0.25 both tracks: sMOTA 1, MOTA 1
    assert [r.TP for r in script.per_threshold] == [0] * 19 + [40] * 20
    assert script.sAMOTA == 20 / 40 and script.AMOTA == 20 / 40
    once = sweep(data, 0.25, protocol=CORRECTED)
    # averaged once: at a1 track 1 stays (TP 20, FN 20): sMOTA_r = min(1, 1 / (2 r)) = 1
    # for r < 1/2, MOTA 1/2
    assert [r.TP for r in once.per_threshold] == [20] * 19 + [40] * 20
    assert once.sAMOTA == pytest.approx(39 / 40) and once.AMOTA == pytest.approx(29.5 / 40)
    ref = script_evaluate([sequence(spec)], 0.25)
    assert (script.sAMOTA, script.AMOTA, script.AMOTP) == (ref["sAMOTA"], ref["AMOTA"],
                                                           ref["AMOTP"])
    assert [r.TP for r in script.per_threshold] == [p["TP"] for p in ref["passes"]]


def test_stale_matched_flag_makes_an_ignorable_box_a_false_positive():
    # g1: t1 (IoU 0.5, ignorable when unmatched), t3 (0.9); g2: t3 (0.8), t2 (0.9);
    # g3: t4 (1.0). With t2 present g1-t3, g2-t2 wins and t1 is unmatched; without
    # t2 (threshold 0.375) t1 takes g1. Scores exact in binary: t3 0.75, t1 0.5,
    # t4 0.375, t2 0.25.
    sim = [[0.5, 0.0, 0.9, 0.0], [0.0, 0.9, 0.8, 0.0], [0.0, 0.0, 0.0, 1.0]]
    trk = [(1, 0.5, None), (2, 0.25, None), (3, 0.75, None), (4, 0.375, None)]
    spec = [{"gt": [1, 2, 3], "trk": trk, "ignorable": [1], "sim": sim} for _ in range(20)]
    script = sweep(flatten([sequence(spec)]), 0.25)
    fresh = sweep(flatten([sequence(spec)]), 0.25, protocol=Protocol(sweep_state="fresh"))
    at_quarter = [i for i, t in enumerate(script.thresholds) if t == 0.25]
    assert at_quarter and any(t == 0.375 for t in script.thresholds)
    # t1 was matched at 0.375, so at 0.25 its 20 unmatched boxes are FPs in the script
    assert {script.per_threshold[i].FP for i in at_quarter} == {20}
    assert {fresh.per_threshold[i].FP for i in at_quarter} == {0}
    assert script.sAMOTA < fresh.sAMOTA
    ref = script_evaluate([sequence(spec)], 0.25)
    assert [p["FP"] for p in ref["passes"]] == [r.FP for r in script.per_threshold]
    assert script.sAMOTA == ref["sAMOTA"]


def test_best_threshold_rule_keeps_every_track_when_no_mota_is_positive():
    # one car tracked by id 1 (0.5); three FP tracks at 0.75 (always kept) and two at
    # 0.25 (only when everything is kept); 10 frames
    trk = [(1, 0.5, 0)] + [(10 + k, 0.75, None) for k in range(3)] + [
        (20 + k, 0.25, None) for k in range(2)]
    spec = [{"gt": [0], "trk": trk} for _ in range(10)]
    script = sweep(flatten([sequence(spec)]), 0.25)
    fresh = sweep(flatten([sequence(spec)]), 0.25, protocol=CORRECTED)
    assert all(r.MOTA == 1 - 30 / 10 for r in fresh.per_threshold)
    assert (fresh.best_threshold, fresh.best.FP, fresh.best.MOTA) == (0.5, 30, -2.0)
    # the script starts from MOTA 0 and needs a strictly higher one: none, so the
    # final pass keeps every track
    assert (script.best_threshold, script.best.FP, script.best.MOTA) == (None, 50, -4.0)
    assert bool(script.best_kept.all())
    ref = script_evaluate([sequence(spec)], 0.25)
    assert (ref["best_threshold"], ref["best"]["FP"]) == (-10000, 50)


# --------------------------------------------------------- the vectorised arithmetic
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.floats(-2, 5, allow_nan=False)),
                min_size=1, max_size=80))
def test_track_sums_are_left_to_right(rows_):
    track = np.array([t for t, _ in rows_])
    values = np.array([v for _, v in rows_])
    sums = track_sums(track, values, 7)
    for t in range(7):
        assert sums[t] == plain_sum(values[track == t].tolist())
    counts = np.bincount(track, minlength=7) + 1
    x = np.resize(values, 7)
    again = repeated_sums(x, counts)
    assert all(again[t] == plain_sum([float(x[t])] * int(counts[t])) for t in range(7))


def test_script_scores_follow_the_passes():
    rng = np.random.default_rng(3)
    track = rng.integers(0, 30, 600)
    raw = np.round(rng.uniform(0, 1, 600), 3)
    chain = ScriptScores(track, raw, 30)
    expect = [mean_as_script(raw[track == t].tolist()) for t in range(30)]
    assert chain.first().tolist() == expect
    moved = 0
    for _ in range(6):
        n = [int((track == t).sum()) for t in range(30)]
        before = expect
        expect = [mean_as_script([expect[t]] * n[t]) for t in range(30)]
        assert chain.next().tolist() == expect
        moved += sum(a != b for a, b in zip(before, expect, strict=True))
    assert moved > 0  # the re-averaging does move scores here
    with pytest.raises(RuntimeError):
        chain.first()


# ------------------------------------------------------ against the literal passes
def drifting_sequences(seed: int) -> list[SequenceData]:
    """Random sequences whose track scores are constant decimals (the drift's worst
    case) or noisy, with ignorable boxes and ignored ground truth."""
    rng = np.random.default_rng(seed)
    seqs = []
    for s in range(int(rng.integers(1, 3))):
        base = np.round(rng.uniform(0, 1, 10), 2)
        noisy = rng.uniform(0, 1, 10) < 0.3
        frames = []
        for _ in range(int(rng.integers(4, 16))):
            g = rng.choice(6, size=int(rng.integers(0, 5)), replace=False)
            t = rng.choice(10, size=int(rng.integers(0, 6)), replace=False)
            sim = rng.uniform(0.05, 1, (len(g), len(t)))
            sim *= rng.uniform(0, 1, sim.shape) < 0.5
            score = base[t] + np.where(noisy[t], np.round(rng.normal(0, 0.05, len(t)), 3), 0)
            frames.append(FrameData(
                gt_ids=g, gt_ignored=rng.uniform(0, 1, len(g)) < 0.15, tracker_ids=t,
                tracker_scores=score, tracker_ignorable=rng.uniform(0, 1, len(t)) < 0.3,
                similarity=sim))
        seqs.append(SequenceData(f"{s:04d}", frames))
    return seqs


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.25, 0.5, 0.7]))
def test_script_protocol_equals_literal_passes(seed, iou):
    seqs = drifting_sequences(seed)
    data = flatten(seqs)
    if data.n_gt == 0:
        return
    got = sweep(data, iou)
    ref = script_evaluate(seqs, iou)
    assert got.thresholds == [float(t) for t in ref["thresholds"]]
    assert got.recalls == ref["recalls"]
    assert [(r.TP, r.FP, r.FN, r.IDS, r.FRAG) for r in got.per_threshold] == [
        (p["TP"], p["FP"], p["FN"], p["IDS"], p["FRAG"]) for p in ref["passes"]]
    # bit for bit: same sums in the same order
    assert (got.sAMOTA, got.AMOTA, got.AMOTP) == (ref["sAMOTA"], ref["AMOTA"], ref["AMOTP"])
    b = ref["best"]
    assert (got.best.TP, got.best.FP, got.best.FN, got.best.IDS, got.best.FRAG) == (
        b["TP"], b["FP"], b["FN"], b["IDS"], b["FRAG"])
    assert got.best.MOTP == b["MOTP"] and got.best.MOTA == b["MOTA"]
    threshold = None if ref["best_threshold"] == -10000 else ref["best_threshold"]
    assert got.best_threshold == threshold


# --------------------------------------------------------------- camera-frame IoU
def script_iou_camera(a: dict, b: dict) -> float:
    """3D IoU of two KITTI camera boxes the way the script forms it: bottom corners
    (x = +-l/2, z = +-w/2 rotated by Ry(ry)) intersected in x-z, height overlap along
    y (the box spans y - h .. y), union from w * l * h."""
    def bottom(box):
        c, s = math.cos(box["ry"]), math.sin(box["ry"])
        pts = []
        for dx, dz in ((1, 1), (1, -1), (-1, -1), (-1, 1)):
            x, z = dx * box["l"] / 2, dz * box["w"] / 2
            pts.append((c * x + s * z + box["x"], -s * x + c * z + box["z"]))
        return Polygon(pts)

    inter_bev = bottom(a).intersection(bottom(b)).area
    top = max(a["y"] - a["h"], b["y"] - b["h"])
    low = min(a["y"], b["y"])
    inter = inter_bev * max(0.0, low - top)
    return inter / (a["w"] * a["l"] * a["h"] + b["w"] * b["l"] * b["h"] - inter)


def camera_rows(boxes: list[dict]) -> TrackingRows:
    n = len(boxes)
    return TrackingRows(
        frame=[0] * n, track_id=list(range(n)), type=["Car"] * n, truncated=[0] * n,
        occluded=[0] * n, alpha=[0.0] * n, bbox=[[0, 0, 50, 50]] * n,
        dims_hwl=[[b["h"], b["w"], b["l"]] for b in boxes],
        location=[[b["x"], b["y"], b["z"]] for b in boxes], rotation_y=[b["ry"] for b in boxes])


def random_camera_boxes(rng, n):
    out = []
    for _ in range(n):
        out.append(dict(x=rng.uniform(-3, 3), y=rng.uniform(1.4, 1.9), z=rng.uniform(10, 16),
                        h=rng.uniform(1.3, 1.8), w=rng.uniform(1.5, 2.0), l=rng.uniform(3.5, 5),
                        ry=rng.uniform(-math.pi, math.pi)))
    return out


def test_camera_frame_iou_is_the_scripts():
    rng = np.random.default_rng(7)
    a, b = random_camera_boxes(rng, 12), random_camera_boxes(rng, 15)
    got = iou3d(ka.boxes_camera_axes(camera_rows(a)), ka.boxes_camera_axes(camera_rows(b)))
    ref = np.array([[script_iou_camera(p, q) for q in b] for p in a])
    assert (ref > 0.05).sum() > 10  # enough overlapping pairs to mean something
    assert np.abs(got - ref).max() < 1e-12


def test_lidar_frame_iou_depends_on_the_calibration():
    # a rig whose rectification pitches the camera by 1 degree: LiDAR-frame IoU moves,
    # the camera-frame IoU (the script's) cannot
    rng = np.random.default_rng(8)
    a, b = random_camera_boxes(rng, 10), random_camera_boxes(rng, 10)
    ra, rb = camera_rows(a), camera_rows(b)
    base = default_calib()
    t = math.radians(1.0)
    pitch = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    tilted = Calib(P2=base.P2, R_rect=pitch, Tr_velo_cam=base.Tr_velo_cam)
    camera = iou3d(ka.boxes_camera_axes(ra), ka.boxes_camera_axes(rb))
    lidar_flat = iou3d(ra.boxes_lidar(base), rb.boxes_lidar(base))
    lidar_tilted = iou3d(ra.boxes_lidar(tilted), rb.boxes_lidar(tilted))
    assert np.abs(lidar_flat - camera).max() < 1e-9  # axis-aligned rig: the same
    assert np.abs(lidar_tilted - camera).max() > 1e-3


# --------------------------------------------------------------------- the options
def test_protocol_values_and_presets():
    assert Protocol() == SCRIPT and SCRIPT.name == "script" and CORRECTED.name == "corrected"
    assert CORRECTED.to_dict() == {"name": "corrected", "score_average": "once",
                                   "iou_frame": "lidar", "sweep_state": "fresh",
                                   "frame_set": "kept"}
    assert Protocol.preset("script", score_average="once").name == "mixed"
    with pytest.raises(InputError, match=r"--score-average must be one of script, once"):
        Protocol(score_average="twice")
    with pytest.raises(InputError, match=r"--protocol must be one of script, corrected"):
        Protocol.preset("paper")


def test_cli_records_protocol_and_rejects_unknown_values(tmp_path, capsys):
    from flowmot.cli import main

    gt = four_cars(30)
    root, res = write_case(tmp_path, {"0000": rows(gt, False)},
                           {"0000": rows(as_results(gt, 0.9), True)})
    out = tmp_path / "m.json"
    base = ["evaluate", "--data", str(root), "--results", str(res), "--no-plot", "--no-hota"]
    assert main(base + ["--json", str(out)]) == 0
    d = json.loads(out.read_text())["Car"]
    assert d["protocol"] == SCRIPT.to_dict()
    assert d["sAMOTA"] < 1e-15  # 4 tracks of 30 rows of 0.9: the artefact
    assert main(base + ["--json", str(out), "--score-average", "once"]) == 0
    d = json.loads(out.read_text())["Car"]
    assert d["protocol"]["score_average"] == "once" and d["protocol"]["name"] == "mixed"
    assert d["sAMOTA"] == 1.0
    capsys.readouterr()
    for flag, value, valid in (("--score-average", "twice", "script, once"),
                               ("--iou-frame", "world", "camera, lidar"),
                               ("--sweep-state", "x", "script, fresh"),
                               ("--frame-set", "all", "sequence, kept"),
                               ("--protocol", "paper", "script, corrected")):
        assert main(base + [flag, value]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and flag in err and valid in err, err


def test_five_hz_rows_outside_the_kept_frames(tmp_path):
    # ground truth on every frame, kept frames even, results on every frame: the
    # script scores the odd-frame rows against no ground truth (FPs) and counts all
    # 10 frames; the corrected protocol drops them and counts 5
    gt = four_cars(10)
    root, res = write_case(tmp_path, {"0000": rows(gt, False)},
                           {"0000": rows(as_results(gt), True)})
    (res / "run.json").write_text(json.dumps({"kept_frames": {"0000": [0, 2, 4, 6, 8]}}))
    from flowmot.evaluate import evaluate_kitti

    script = evaluate_kitti(root, res, progress=False, with_hota=False)
    d = script.results[0].to_dict()
    assert (d["frames"], d["TP"], d["FN"], d["FP"], d["FAR"]) == (10, 20, 0, 20, 2.0)
    assert any("scored against no ground truth" in n for n in script.notes)
    corrected = evaluate_kitti(root, res, progress=False, with_hota=False, protocol=CORRECTED)
    d = corrected.results[0].to_dict()
    assert (d["frames"], d["TP"], d["FN"], d["FP"], d["FAR"]) == (10 // 2, 20, 0, 0, 0.0)


def test_frame_iou3d_equals_per_frame_iou3d():
    rng = np.random.default_rng(11)
    a, b = random_camera_boxes(rng, 40), random_camera_boxes(rng, 45)
    ba, bb = ka.boxes_camera_axes(camera_rows(a)), ka.boxes_camera_axes(camera_rows(b))
    bb[7] = ba[3]  # an identical pair: exactly 1
    gs = [slice(0, 0), slice(0, 9), slice(9, 9), slice(9, 25), slice(25, 40)]
    ts = [slice(0, 4), slice(4, 16), slice(16, 20), slice(20, 20), slice(20, 45)]
    got = ka.frame_iou3d(ba, bb, gs, ts)
    for g, t, m in zip(gs, ts, got, strict=True):
        assert m.shape == (g.stop - g.start, t.stop - t.start)
        assert np.abs(m - iou3d(ba[g], bb[t])).max(initial=0.0) < 1e-12
    assert got[1][3, 3] == 1.0
    assert sum(int((m > 0).sum()) for m in got) > 20
