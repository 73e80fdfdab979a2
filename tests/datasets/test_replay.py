"""``flowmot simulate --replay``: a root's labelled objects re-cast with lidar_sim.

Reference: a simulated root (flat ground, no structures, so the world around the objects
is the same in both) replayed from its labels and oxts only must give back the same
per-object point counts; its flow must carry every point onto its object's next box, as
the box poses read back from the written labels and oxts say.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti
from flowmot.boxes import transform_boxes, wrap_angle
from flowmot.cli import main
from flowmot.datasets import SimulationSettings, simulate_dataset
from flowmot.datasets.replay import ReplaySettings, replay_dataset
from flowmot.errors import InputError

BARE = dict(guard_rails=False, buildings=False, roadside_clutter=False, terrain_roughness=0.0,
            terrain_undulation=0.0, terrain_verge=0.0)
REAL = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
        / "kitti-tracking-train-labels")


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("src") / "root"
    simulate_dataset(root, SimulationSettings(env="two-way", sequences=1, frames=12,
                                              lidar="vlp16", seed=3, val_fraction=0.0,
                                              env_config=BARE), show_progress=False)
    (root / "detection" / "pointrcnn_Car_val").mkdir(parents=True)
    (root / "detection" / "pointrcnn_Car_val" / "0000.txt").write_text("")  # copied as is
    return root


@pytest.fixture(scope="module")
def replayed(source, tmp_path_factory):
    before = _digest(source)
    out = tmp_path_factory.mktemp("out") / "replay"
    records = replay_dataset(out, ReplaySettings(str(source), ("0000",), lidar="vlp16",
                                                 world="flat"), show_progress=False)
    assert _digest(source) == before  # the source is never written
    return out, records


def _counts(npz: Path) -> dict[int, int]:
    ids, n = np.unique(np.load(npz)["instance1"], return_counts=True)
    return {int(i): int(c) for i, c in zip(ids, n, strict=True) if i >= 0}


def test_per_object_point_counts_match_the_original_scans(source, replayed):
    out, records = replayed
    assert records[0]["oxts"] == "kitti" and records[0]["frames"] == 12
    rows = kitti.read_tracking(source / "training" / "label_02" / "0000.txt")
    compared = 0
    for pair in sorted((source / "scene_flow" / "0000").glob("*.npz")):
        mine = _counts(out / "scene_flow" / "0000" / pair.name)
        labelled = set(rows.track_id[rows.frame == int(pair.stem)].tolist())
        scan = np.load(pair)
        for track, n in _counts(pair).items():
            # objects outside the labels are not replayed, nor is the shadow they cast
            if n >= 50 and track in labelled and not _shadowed(scan, track, labelled):
                assert abs(mine.get(track, 0) / n - 1) <= 0.1, (pair.name, track)
                compared += 1
    assert compared >= 20


def _shadowed(scan, track: int, labelled: set[int]) -> bool:
    """Whether points of an object outside the labels (not replayed) lie in front of
    ``track``'s points, within its azimuth span and 0.02 rad of it."""
    inst, pos = scan["instance1"], scan["pos1"]
    azimuth = np.arctan2(pos[:, 1], pos[:, 0])
    reach = np.hypot(pos[:, 0], pos[:, 1])
    own = inst == track
    centre = np.arctan2(np.sin(azimuth[own]).mean(), np.cos(azimuth[own]).mean())
    offset = wrap_angle(azimuth - centre)
    lo, hi = offset[own].min() - 0.02, offset[own].max() + 0.02
    others = (inst >= 0) & ~np.isin(inst, list(labelled))
    return bool((others & (offset >= lo) & (offset <= hi) & (reach < reach[own].max())).any())


def test_labels_and_calib_are_copied_and_detections_written(source, replayed):
    out, _ = replayed
    for part in ("label_02", "calib"):
        assert (out / "training" / part / "0000.txt").read_bytes() == \
            (source / "training" / part / "0000.txt").read_bytes()
    assert (out / "detection" / "pointrcnn_Car_val" / "0000.txt").read_text() == ""
    dets = kitti.read_detections(out / "detection" / "pointrcnn-kitti_Car_train" / "0000.txt")
    assert len(dets) > 0 and set(dets.type) == {"Car"}
    assert (out / "splits" / "train.txt").read_text().split() == ["0000"]


def test_source_detections_named_like_the_replays_own_are_not_copied(source, replayed):
    # the simulated source holds its own pointrcnn-kitti files; the replay's detections are
    # its own (detected on its scans), and the record names the folder it did not copy
    out, records = replayed
    name = "pointrcnn-kitti_Car_train"
    assert (source / "detection" / name / "0000.txt").is_file()
    assert records[0]["source_detections_shadowed"] == sorted(
        d.name for d in (source / "detection").iterdir() if d.name.startswith("pointrcnn-kitti"))
    assert (out / "detection" / name / "0000.txt").read_bytes() != \
        (source / "detection" / name / "0000.txt").read_bytes()


def test_flow_carries_points_onto_their_next_box(replayed):
    out, _ = replayed
    root = out / "training"
    calib = kitti.read_calib(root / "calib" / "0000.txt")
    rows = kitti.read_tracking(root / "label_02" / "0000.txt").without_dontcare()
    poses = kitti.oxts_to_lidar_poses(kitti.read_oxts(root / "oxts" / "0000.txt"), calib)
    boxes = rows.boxes_lidar(calib)
    checked = 0
    for f in range(11):
        pair = np.load(out / "scene_flow" / "0000" / f"{f:06d}.npz")
        for track in np.unique(pair["instance1"][pair["instance1"] >= 0]):
            at0 = np.flatnonzero((rows.frame == f) & (rows.track_id == track))
            at1 = np.flatnonzero((rows.frame == f + 1) & (rows.track_id == track))
            if not (len(at0) and len(at1)):
                continue
            b0 = transform_boxes(boxes[at0], poses[f])[0]  # world
            b1 = transform_boxes(boxes[at1], poses[f + 1])[0]
            p = pair["pos1"][pair["instance1"] == track].astype(np.float64)
            w = p @ poses[f][:3, :3].T + poses[f][:3, 3]
            d = wrap_angle(b1[6] - b0[6])
            rot = np.array([[np.cos(d), -np.sin(d), 0], [np.sin(d), np.cos(d), 0], [0, 0, 1]])
            w1 = (w - b0[:3]) @ rot.T + b1[:3]
            expected = (w1 - poses[f + 1][:3, 3]) @ poses[f + 1][:3, :3]
            got = p + pair["flow"][pair["instance1"] == track]
            np.testing.assert_allclose(got, expected, atol=2e-3)  # label text: 6 decimals
            checked += 1
    assert checked >= 20


def test_without_oxts_the_ego_path_comes_from_the_labels(source, tmp_path):
    src = tmp_path / "src"
    shutil.copytree(source, src)
    (src / "training" / "oxts" / "0000.txt").unlink()
    out = tmp_path / "out"
    records = replay_dataset(out, ReplaySettings(str(src), ("0000",), lidar="vlp16",
                                                 world="flat"), show_progress=False)
    assert records[0]["oxts"] == "labels"
    calib = kitti.read_calib(src / "training" / "calib" / "0000.txt")
    truth = kitti.oxts_to_lidar_poses(kitti.read_oxts(source / "training" / "oxts"
                                                      / "0000.txt"), calib)
    mine = kitti.oxts_to_lidar_poses(kitti.read_oxts(out / "training" / "oxts" / "0000.txt"),
                                     calib)
    step_t = np.linalg.norm(np.diff(truth[:, :2, 3], axis=0), axis=1)
    step_m = np.linalg.norm(np.diff(mine[:, :2, 3], axis=0), axis=1)
    np.testing.assert_allclose(step_m, step_t, atol=0.05)


def _bad_copy(source: Path, tmp_path: Path, edit) -> Path:
    src = tmp_path / "bad"
    shutil.copytree(source, src)
    label = src / "training" / "label_02" / "0000.txt"
    lines = label.read_text().splitlines()
    label.write_text("\n".join(edit(lines)) + "\n")
    return src


def test_bad_inputs_give_one_line_errors(source, tmp_path, capsys):
    def zero_size(lines):
        parts = lines[2].split()
        parts[10] = "0.000000"  # height
        return lines[:2] + [" ".join(parts)] + lines[3:]

    src = _bad_copy(source, tmp_path, zero_size)
    with pytest.raises(InputError, match=r"label_02/0000.txt:3: box of size"):
        replay_dataset(tmp_path / "o1", ReplaySettings(str(src), ("0000",), lidar="vlp16"))
    with pytest.raises(InputError, match="outside the replayed root"):
        replay_dataset(source / "inside", ReplaySettings(str(source), ("0000",)))
    oxts = source / "training" / "oxts" / "0000.txt"
    short = tmp_path / "short"
    shutil.copytree(source, short)
    (short / "training" / "oxts" / "0000.txt").write_text(
        "\n".join(oxts.read_text().splitlines()[:5]) + "\n")
    code = main(["simulate", "--replay", str(short), "--out", str(tmp_path / "o2"),
                 "--lidar", "vlp16", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "0000.txt" in err, err
    no_imu = tmp_path / "no_imu"
    shutil.copytree(source, no_imu)
    calib = no_imu / "training" / "calib" / "0000.txt"
    calib.write_text("".join(line + "\n" for line in calib.read_text().splitlines()
                             if not line.startswith("Tr_imu")))
    with pytest.raises(InputError, match=r"calib/0000.txt: calib has no Tr_imu_to_velo"):
        replay_dataset(tmp_path / "o3", ReplaySettings(str(no_imu), ("0000",)))
    assert not any((tmp_path / o).exists() for o in ("o1", "o2", "o3"))


def test_overlapping_labels_are_replayed_and_counted(source, tmp_path):
    def overlap(lines):  # a second object where the first one stands
        parts = lines[0].split()
        parts[1] = "999"
        return lines + [" ".join(parts)]

    src = _bad_copy(source, tmp_path, overlap)
    records = replay_dataset(tmp_path / "o", ReplaySettings(str(src), ("0000",), lidar="vlp16",
                                                            world="flat"), show_progress=False)
    assert records[0]["overlapping_pairs"] >= 1


@pytest.mark.slow
@pytest.mark.skipif(not REAL.is_dir(), reason="no real KITTI labels here")
def test_a_real_sequence_replays(tmp_path):
    code = main(["simulate", "--replay", str(REAL), "--sequences", "0017", "--out",
                 str(tmp_path / "r"), "--lidar", "vlp16", "--no-progress"])
    assert code == 0
    record = (tmp_path / "r" / "replay" / "0017.json").read_text()
    assert '"oxts": "labels"' in record
    assert len(list((tmp_path / "r" / "scene_flow" / "0017").glob("*.npz"))) == 144
