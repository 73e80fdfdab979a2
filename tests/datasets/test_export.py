"""``flowmot simulate`` output read back through flowmot.kitti (tiny: VLP-16, few frames)."""

from __future__ import annotations

import errno
import hashlib
from pathlib import Path

import numpy as np
import pytest

from envs.lidar_env import LidarTrafficEnv
from flowmot import kitti
from flowmot.cli import main
from flowmot.datasets import SimulationSettings, simulate_dataset
from flowmot.datasets import export as export_module
from flowmot.datasets.export import sequence_seeds
from flowmot.errors import FlowMOTError, InputError

SETTINGS = SimulationSettings(env="highway", sequences=2, frames=4, lidar="vlp16", seed=11)


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sim") / "root"
    simulate_dataset(root, SETTINGS, command="test", show_progress=False)
    return root


def _env_infos(index: int) -> list[dict]:
    env = LidarTrafficEnv(SETTINGS.env, SETTINGS.env_overrides())
    _, info = env.reset(seed=sequence_seeds(SETTINGS.seed, index)[0])
    infos = [info]
    for _ in range(SETTINGS.frames - 1):
        infos.append(env.step(1)[4])
    return infos


def test_layout_and_splits(dataset):
    assert (dataset / "splits" / "train.txt").read_text().split() == ["0000"]
    assert (dataset / "splits" / "val.txt").read_text().split() == ["0001"]
    assert kitti.split_sequences(dataset, "val") == ["0001"]
    assert "Seed: 11" in (dataset / "README").read_text()
    assert not (dataset / ".flowmot" / "partial").exists()
    for seq, split in (("0000", "train"), ("0001", "val")):
        for category in ("Car", "Pedestrian", "Cyclist"):
            path = dataset / "detection" / f"pointrcnn-kitti_{category}_{split}" / f"{seq}.txt"
            dets = kitti.read_detections(path)  # parses
            assert set(dets.type) <= {category}
    assert kitti.read_calib(dataset / "training" / "calib" / "0000.txt").allclose(
        kitti.default_calib())


def test_labels_equal_the_env_boxes_after_the_camera_round_trip(dataset):
    infos = _env_infos(0)
    sequence = kitti.KittiSequence(dataset, "0000", detections="pointrcnn-kitti_Car_train")
    assert len(sequence) == SETTINGS.frames
    width, height = sequence.calib.image_size
    labelled = 0
    for frame, info in zip(sequence, infos, strict=True):
        np.testing.assert_array_equal(frame.points, info["lidar"]["points"])
        rows = frame.labels
        assert len(rows) > 0
        boxes = rows.boxes_lidar(sequence.calib)
        for tid, box, category in zip(rows.track_id, boxes, rows.type, strict=True):
            k = int(np.flatnonzero(info["track_ids"] == tid)[0])
            np.testing.assert_allclose(box[:6], info["boxes"][k, :6], atol=2e-6)
            assert np.cos(box[6] - info["boxes"][k, 6]) == pytest.approx(1.0, abs=1e-9)
            assert category == info["categories"][k]
            labelled += 1
        assert (rows.bbox[:, [0, 2]] >= 0).all() and (rows.bbox[:, [0, 2]] <= width - 1).all()
        assert (rows.bbox[:, [1, 3]] >= 0).all() and (rows.bbox[:, [1, 3]] <= height - 1).all()
        assert (rows.bbox[:, 2] > rows.bbox[:, 0]).all()
        assert set(rows.truncated.tolist()) <= {0, 1, 2}
        assert set(rows.occluded.tolist()) <= {0, 1, 2, 3}
        # only objects in front of the camera (KITTI labels the camera view)
        assert (rows.location[:, 2] > 0).all()
        # poses: oxts round trip gives the env's ego motion
        rel = np.linalg.inv(sequence.poses_world_lidar[0]) @ frame.pose_world_lidar
        rel_env = np.linalg.inv(infos[0]["ego_pose"]) @ info["ego_pose"]
        np.testing.assert_allclose(rel, rel_env, atol=1e-4)
    assert labelled >= SETTINGS.frames
    assert sequence.detections is not None


def test_scene_flow_pairs_match_the_scans(dataset):
    seq = "0001"
    files = sorted((dataset / "scene_flow" / seq).glob("*.npz"))
    assert [f.stem for f in files] == [f"{i:06d}" for i in range(SETTINGS.frames - 1)]
    infos = _env_infos(1)
    for f, path in enumerate(files):
        pair = np.load(path)
        assert set(pair.files) == {"pos1", "pos2", "flow", "instance1", "instance2",
                                   "ground1", "ground2"}
        v1 = kitti.read_velodyne(dataset / "training" / "velodyne" / seq / f"{f:06d}.bin")
        v2 = kitti.read_velodyne(dataset / "training" / "velodyne" / seq / f"{f + 1:06d}.bin")
        np.testing.assert_array_equal(pair["pos1"], v1[:, :3])
        np.testing.assert_array_equal(pair["pos2"], v2[:, :3])
        assert pair["pos1"].dtype == np.float32 and pair["flow"].dtype == np.float32
        np.testing.assert_array_equal(pair["flow"], infos[f + 1]["flow"])
        np.testing.assert_array_equal(pair["instance1"], infos[f]["lidar"]["instance"])
        np.testing.assert_array_equal(pair["ground2"], infos[f + 1]["lidar"]["ground"])


def test_same_seed_and_flags_give_identical_bytes(dataset, tmp_path):
    other = tmp_path / "again"
    simulate_dataset(other, SETTINGS, command="test", show_progress=False)
    assert tree_digest(other) == tree_digest(dataset)


def test_parallel_workers_write_the_same_bytes(dataset, tmp_path):
    other = tmp_path / "parallel"
    simulate_dataset(other, SETTINGS, workers=2, command="test", show_progress=False)
    assert tree_digest(other) == tree_digest(dataset)


def test_rerun_skips_complete_and_redoes_incomplete(tmp_path, monkeypatch):
    settings = SimulationSettings(sequences=2, frames=2, lidar="vlp16", seed=1)
    root = tmp_path / "r"
    simulate_dataset(root, settings, show_progress=False)
    before = tree_digest(root)
    calls = []
    real = export_module.simulate_sequence

    def counting(partial, index, *args, **kwargs):
        calls.append(index)
        return real(partial, index, *args, **kwargs)

    monkeypatch.setattr("flowmot.datasets.layout.simulate_sequence", counting)
    simulate_dataset(root, settings, show_progress=False)
    assert calls == []
    (root / ".flowmot" / "complete" / "0001").unlink()  # as if interrupted
    (root / "training" / "velodyne" / "0001" / "000001.bin").unlink()
    simulate_dataset(root, settings, show_progress=False)
    assert calls == [1]
    assert tree_digest(root) == before


def test_refuses_foreign_folders_and_other_settings(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    settings = SimulationSettings(sequences=1, frames=2, lidar="vlp16")
    with pytest.raises(InputError, match="not a flowmot simulate dataset"):
        simulate_dataset(foreign, settings, show_progress=False)
    ours = tmp_path / "ours"
    simulate_dataset(ours, settings, show_progress=False)
    with pytest.raises(InputError, match="frames 2 -> 3"):
        simulate_dataset(ours, SimulationSettings(sequences=1, frames=3, lidar="vlp16"),
                         show_progress=False)


def test_full_disk_leaves_no_complete_looking_sequence(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("flowmot.datasets.export.save_npz", full)
    root = tmp_path / "full"
    with pytest.raises(FlowMOTError, match="disk full"):
        simulate_dataset(root, SimulationSettings(sequences=1, frames=3, lidar="vlp16"),
                         show_progress=False)
    assert not (root / ".flowmot" / "complete").exists()
    assert not (root / "training" / "velodyne" / "0000").exists()
    assert not (root / "splits").exists()


def test_an_episode_whose_ego_crashes_is_redrawn(tmp_path, monkeypatch):
    real_step = LidarTrafficEnv.step

    def crashing_step(self, action):
        obs, reward, terminated, truncated, info = real_step(self, action)
        info["crashed"] = True
        return obs, reward, True, truncated, info

    monkeypatch.setattr(LidarTrafficEnv, "step", crashing_step)
    monkeypatch.setattr(export_module, "MAX_ATTEMPTS", 3)
    seen = []
    attempt = export_module.simulate_sequence(
        tmp_path / "p", 0, SimulationSettings(frames=3, lidar="vlp16"), seen.append)
    assert attempt == 2  # two episodes abandoned, the last one kept
    assert sum(seen) == 3  # the progress bar was wound back for the abandoned ones
    assert len(list((tmp_path / "p" / "scene_flow" / "0000").glob("*.npz"))) == 2


@pytest.mark.parametrize("flags, message", [
    (["--env", "racetrack"], "valid: highway, merge"),
    (["--detector", "yolo"], "pointrcnn-kitti, pointrcnn-iid, perfect, noisy"),
    (["--lidar", "hdl32"], "hdl64e"),
    (["--hz", "0"], "--hz: must be a finite number > 0"),
    (["--frames", "1"], "--frames: must be an integer >= 2"),
    (["--ego-speed", "-3"], "--ego-speed: must be a finite number >= 0"),
    (["--parked-density", "1.5"], "--parked-density: must be a finite number >= 0 and <= 1"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys, flags, message):
    code = main(["simulate", "--out", str(tmp_path / "x"), "--no-progress", *flags])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_cli_writes_a_dataset(tmp_path, capsys):
    code = main(["simulate", "--out", str(tmp_path / "c"), "--sequences", "1", "--frames", "2",
                 "--lidar", "vlp16", "--env", "two-way", "--no-progress", "--ego-speed", "8",
                 "--parked-density", "0"])
    assert code == 0
    marker = (tmp_path / "c" / "flowmot_dataset.json").read_text()
    assert '"ego_speed": 8.0' in marker and '"parked_density": 0.0' in marker
    assert "flowmot simulate --out ROOT --env two-way --sequences 1 --frames 2" in (
        tmp_path / "c" / "README").read_text()
    assert kitti.split_sequences(tmp_path / "c", "all") == ["0000"]


@pytest.mark.slow
def test_hdl64e_demo_sized_sequence_reads_back(tmp_path):
    settings = SimulationSettings(sequences=1, frames=10, seed=0)
    simulate_dataset(tmp_path / "hdl", settings, show_progress=False)
    seq = kitti.KittiSequence(tmp_path / "hdl", "0000", detections="pointrcnn-kitti_Car_train")
    frame = seq[5]
    assert 90_000 < len(frame.points) <= 128_000  # KITTI-like ~100-125k points
    assert len(frame.labels) > 3 and frame.detections is not None
    pair = np.load(tmp_path / "hdl" / "scene_flow" / "0000" / "000005.npz")
    assert len(pair["pos1"]) == len(frame.points)
