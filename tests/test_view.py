"""flowmot view: the recording read back with Rerun's own reader, against the files."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest

from flowmot import kitti, preprocess
from flowmot.cli import main
from flowmot.errors import InputError
from flowmot.pipeline import TrackConfig, track_root
from flowmot.view import parse_frame_range
from flowmot.view.scene import flow_input_index
from tests.track.kitti_root import DETECTIONS, write_root

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / ".." / "shared" / "data"
FRAMES = 10


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 10-frame root, FlowMOT (nn flow, cached) and AB3DMOT results of it."""
    base = tmp_path_factory.mktemp("view")
    root = base / "root"
    truth = write_root(root, {"0000": {"frames": FRAMES}})
    results = {}
    for tracker, flow in (("flowmot", "nn"), ("ab3dmot", "zero")):
        results[tracker] = base / tracker
        track_root(root, results[tracker],
                   TrackConfig(tracker=tracker, flow=flow, split="val", progress=False))
    return root, results, truth["0000"]


def _view(root, results, *extra) -> int:
    argv = ["view", "--data", str(root), "--quiet"]
    for folder in results:
        argv += ["--results", str(folder)]
    return main(argv + [str(e) for e in extra])


def _read(path: Path) -> dict:
    """``{entity: {frame: {column: value}}}`` from the file, static rows at frame None."""
    import rerun.chunk as rc

    table: dict = defaultdict(dict)
    for chunk in rc.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in ("rerun.controls.RowId",
                                                             "frame", "log_time")]
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names \
            else [None] * batch.num_rows
        for row, frame in enumerate(frames):
            cells = table[chunk.entity_path].setdefault(frame, {})
            cells.update({n: batch.column(n)[row].as_py() for n in names})
    return table


def _rows_per_frame(path: Path) -> Counter:
    """Rows per frame counted from the text itself (frame first; labels and results
    space-separated, AB3DMOT detections comma-separated; DontCare rows left out)."""
    counts: Counter = Counter()
    for line in path.read_text().splitlines():
        cols = line.replace(",", " ").split()
        if cols and "DontCare" not in cols[:3]:
            counts[int(cols[0])] += 1
    return counts


@pytest.fixture(scope="module")
def recording(run, tmp_path_factory):
    pytest.importorskip("rerun")
    root, results, _ = run
    out = tmp_path_factory.mktemp("rrd") / "run.rrd"
    assert _view(root, results.values(), "--save", out) == 0
    return _read(out)


def test_entities_and_the_frame_timeline(recording):
    expected = {"/world", "/world/ego", "/world/ego/scan", "/world/ego/flow",
                "/world/ego/truth", "/world/ego/detections", "/world/ego/camera",
                "/world/ego_path", "/world/ego/tracks/flowmot", "/world/ego/tracks/ab3dmot",
                "/world/trails/flowmot", "/world/trails/ab3dmot"}
    assert expected <= set(recording)
    for entity in ("/world/ego", "/world/ego/scan", "/world/ego/truth",
                   "/world/ego/tracks/flowmot"):
        assert sorted(recording[entity]) == list(range(FRAMES)), entity
    camera = recording["/world/ego/camera"][None]
    assert camera["Pinhole:resolution"] == [[1242.0, 375.0]]


def test_box_counts_per_frame_match_the_label_detection_and_results_files(run, recording):
    root, results, _ = run
    files = {"/world/ego/truth": kitti.label_path(root, "0000"),
             "/world/ego/detections": kitti.detection_path(root, DETECTIONS, "0000")}
    for name, folder in results.items():
        files[f"/world/ego/tracks/{name}"] = kitti.results_path(folder, "0000")
    for entity, path in files.items():
        expected = _rows_per_frame(path)
        got = {f: len(cells["Boxes3D:half_sizes"]) for f, cells in recording[entity].items()}
        assert got == {f: expected.get(f, 0) for f in range(FRAMES)}, entity
        assert sum(got.values()) > 0


def test_truth_boxes_sit_where_the_scene_put_them(run, recording):
    _, _, truth = run
    for frame in range(FRAMES):
        cells = recording["/world/ego/truth"][frame]
        order = np.argsort(cells["track_id"])
        centres = np.array(cells["Boxes3D:centers"])[order]
        np.testing.assert_allclose(centres, truth["boxes"][frame][:, :3], atol=1e-3)
        half = np.array(cells["Boxes3D:half_sizes"])[order]
        np.testing.assert_allclose(2 * half, truth["boxes"][frame][:, 3:6], atol=1e-3)
        x, y, z, w = np.array(cells["Boxes3D:quaternions"])[order].T  # about +z only
        np.testing.assert_allclose(np.c_[x, y], 0.0, atol=1e-6)
        turn = 2 * np.arctan2(z, w) - truth["boxes"][frame][:, 6]
        np.testing.assert_allclose(np.cos(turn), 1.0, atol=1e-5)


def test_each_track_id_keeps_one_colour_in_every_frame_and_its_trail(recording):
    from flowmot.viz import track_colour

    for name in ("flowmot", "ab3dmot"):
        colours = defaultdict(set)
        for entity in (f"/world/ego/tracks/{name}", f"/world/trails/{name}"):
            column = "Boxes3D:colors" if "tracks" in entity else "LineStrips3D:colors"
            for cells in recording[entity].values():
                for track_id, rgba in zip(cells["track_id"], cells.get(column) or [],
                                          strict=True):
                    colours[track_id].add(rgba)
        assert len(colours) >= 3
        for track_id, seen in colours.items():
            assert len(seen) == 1, (name, track_id, seen)
            r, g, b = (round(255 * c) for c in track_colour(track_id))
            assert seen == {(r << 24) | (g << 16) | (b << 8) | 255}


def test_flow_arrows_are_the_cached_flow_of_the_points_flowmot_used(run, recording):
    """Arrows start on the previous frame's flow-input points and are rows of the cache
    entry ``flowmot track`` wrote (read here straight from its .npz)."""
    root, results, _ = run
    import json

    key = json.loads((results["flowmot"] / "run.json").read_text())["resolved"]["flow_cache_key"]
    entries = sorted((root / "cache" / "scene_flow").glob("*/0000/*.npz"))
    assert len(entries) == FRAMES - 1 and key
    for entry in entries:
        frame_b = int(entry.stem.split("_")[1])
        cached = np.load(entry)["flow"]
        cells = recording["/world/ego/flow"][frame_b]
        vectors = np.array(cells["Arrows3D:vectors"])
        assert len(vectors) == min(len(cached), 1500) > 0
        distance = np.abs(vectors[:, None, :] - cached[None, :, :]).sum(axis=2).min(axis=1)
        assert distance.max() < 1e-5
    assert len(recording["/world/ego/flow"][0].get("Arrows3D:vectors") or []) == 0


def test_commands_that_do_not_view_import_no_rerun():
    code = ("import sys; import flowmot.cli, flowmot.view, flowmot.pipeline; "
            "flowmot.cli.build_parser().format_help(); print('rerun' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert done.stdout.strip() == "False", done.stdout + done.stderr


def test_without_the_extra_the_error_names_the_pip_command(run):
    root, results, _ = run
    code = ("import sys; sys.modules['rerun'] = None; from flowmot.cli import main; "
            f"sys.exit(main(['view', '--data', {str(root)!r}, '--save', 'x.rrd']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and 'pip install -e ".[viz]"' in done.stderr
    assert not (REPO / "x.rrd").exists()
    helps = subprocess.run([sys.executable, "-c", "import sys; sys.modules['rerun'] = None; "
                            "from flowmot.cli import main; sys.exit(main(['view', '--help']))"],
                           capture_output=True, text=True, cwd=REPO, timeout=120)
    assert helps.returncode == 0 and "--save FILE.rrd" in helps.stdout


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


def test_bad_input_is_one_line_and_writes_nothing(run, tmp_path, capsys):
    pytest.importorskip("rerun")
    import shutil

    root, results, _ = run
    out = tmp_path / "v.rrd"
    other = tmp_path / "other"
    shutil.copytree(results["ab3dmot"], other)
    shutil.copy(kitti.results_path(other, "0000"), kitti.results_path(other, "0007"))
    assert _view(root, [other], "--save", out) == 2
    _one_line_error(capsys, "sequence 0007 that the root lacks", "0007.txt")
    assert _view(root, results.values(), "--frames", "5:50", "--save", out) == 2
    _one_line_error(capsys, "--frames 5:50", "frames 0..9")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert _view(root, results.values(), "--save", blocker / "v.rrd") == 2
    _one_line_error(capsys, "--save", "cannot write")
    assert _view(root, results.values(), "--save", tmp_path / "v.txt") == 2
    _one_line_error(capsys, "--save", ".rrd")
    assert _view(root, results.values(), "--flow", "oracle", "--save", out) == 2
    _one_line_error(capsys, "--flow must be")
    assert _view(root, [tmp_path / "nowhere"], "--save", out) == 2
    _one_line_error(capsys, "nowhere", "no data/ folder")
    assert _view(root, results.values(), "--sequence", "42", "--save", out) == 2
    _one_line_error(capsys, "--sequence 0042: not in the root (it has 0000)")
    assert _view(root, results.values(), "--detections", "nope", "--save", out) == 2
    _one_line_error(capsys, "--detections nope: no file for sequence 0000")
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
        "a-file", "other"]


@pytest.mark.parametrize(("text", "expected"), [
    (None, (0, 10)), ("2:5", (2, 5)), ("3:", (3, 10)), (":4", (0, 4)), ("7", (7, 8))])
def test_frame_ranges(text, expected):
    assert parse_frame_range(text, 10, "0000") == expected


@pytest.mark.parametrize("text", ["0:11", "5:5", "-1:3", "a:b", "1:2:3", "10"])
def test_frame_ranges_outside_or_malformed(text):
    with pytest.raises(InputError, match="--frames"):
        parse_frame_range(text, 10, "0000")


def test_flow_input_rows_select_the_points_flowmot_uses_on_a_real_scan():
    scans = sorted((REAL / "kitti-raw-2011_09_26-sample" / "velodyne_points" /
                    "data").glob("*.bin"))
    if not scans:
        pytest.skip("real KITTI scans not present")
    xyz = kitti.read_velodyne(scans[0])[:, :3].astype(np.float64)
    rows, points = flow_input_index(xyz, preprocess.KITTI_HALF_FOV_DEG, 10.0)
    expected = preprocess.flow_input_points(xyz, preprocess.KITTI_HALF_FOV_DEG, 10.0)
    assert 1000 < len(rows) < len(xyz)
    np.testing.assert_array_equal(points, expected)
    np.testing.assert_array_equal(xyz[rows], expected)


def test_real_kitti_labels_give_one_box_per_row_without_dontcare(tmp_path):
    """Sequence 0000 of the real KITTI labels (with DontCare, Van, Pedestrian...) as a
    label-only root: every frame's truth boxes are the file's non-DontCare rows."""
    pytest.importorskip("rerun")
    labels = REAL / "kitti-tracking-train-labels"
    if not (labels / "label_02" / "0000.txt").is_file():
        pytest.skip("real KITTI labels not present")
    root = tmp_path / "root" / "training"
    root.mkdir(parents=True)
    for part in ("label_02", "calib"):
        (root / part).symlink_to((labels / part).resolve())
    out = tmp_path / "real.rrd"
    assert main(["view", "--data", str(root.parent), "--sequence", "0000", "--frames",
                 "0:30", "--save", str(out), "--quiet"]) == 0
    truth = _read(out)["/world/ego/truth"]
    expected = _rows_per_frame(labels / "label_02" / "0000.txt")
    assert {f: len(c["Boxes3D:half_sizes"]) for f, c in truth.items()} == \
        {f: expected.get(f, 0) for f in range(30)}
    assert sum(expected[f] for f in range(30)) > 30


def test_demo_recording_holds_the_5hz_runs_and_their_flow_pairs(run, tmp_path):
    """``flowmot demo --rerun``'s recording, on 5 Hz results: tracks and arrows only on the
    kept (even) frames, arrows from the 5 Hz pairs (t-2, t) of the cache."""
    pytest.importorskip("rerun")
    from flowmot.experiments.demo import TRACKER_NAMES, DemoConfig, record_demo

    root, _, _ = run
    for tracker in TRACKER_NAMES:
        track_root(root, tmp_path / "results" / f"{tracker}_5hz",
                   TrackConfig(tracker=tracker, flow="nn", hz=5.0, split="all",
                               progress=False))
    recording = _read(record_demo(tmp_path, root, DemoConfig()))
    tracks = recording["/world/ego/tracks/flowmot_5hz"]
    assert {f for f, c in tracks.items() if c["Boxes3D:half_sizes"]} == {0, 2, 4, 6, 8}
    arrows = {f for f, c in recording["/world/ego/flow"].items() if c.get("Arrows3D:vectors")}
    assert arrows == {2, 4, 6, 8}
    trails = recording["/world/trails/flowmot_5hz"][4]["LineStrips3D:strips"]
    assert max(len(strip) for strip in trails) == 3  # frames 0, 2, 4: odd frames keep it
    assert sorted((root / "cache" / "scene_flow").glob("*/0000/000002_000004.npz"))


def test_live_env_recording_has_each_printed_frame_and_its_tracklets(tmp_path, capsys):
    pytest.importorskip("rerun")
    pytest.importorskip("highway_env")
    import importlib.util
    import re

    spec = importlib.util.spec_from_file_location("live_env_example",
                                                  REPO / "examples" / "live_env.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    out = tmp_path / "live.rrd"
    assert example.main(["--frames", "3", "--lidar", "vlp16", "--rerun-save", str(out)]) == 0
    printed = {int(f): int(n) for f, n in
               re.findall(r"frame +(\d+): +(\d+) tracklets", capsys.readouterr().out)}
    recording = _read(out)
    tracks = recording["/world/ego/tracks/flowmot"]
    assert {f: len(c["Boxes3D:half_sizes"]) for f, c in tracks.items()} == printed
    assert len(printed) == 3 and sum(printed.values()) > 0
    flow = recording["/world/ego/flow"]
    assert not flow[0].get("Arrows3D:vectors") and flow[2]["Arrows3D:vectors"]


def test_the_cli_colour_choices_are_the_library_modes():
    from flowmot.cli.view import _COLOURS
    from flowmot.view import COLOUR_MODES

    assert _COLOURS == COLOUR_MODES


def test_spawn_without_a_display_is_one_line(run, monkeypatch, capsys):
    pytest.importorskip("rerun")
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is Linux's")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    root, results, _ = run
    assert _view(root, results.values(), "--frames", "0:2") == 2
    _one_line_error(capsys, "--spawn: no display", "--save FILE.rrd")


def test_real_scans_with_flow_computed_by_an_estimator(tmp_path):
    """Three real HDL-64E scans as a root: every point recorded, and ``--flow nn`` arrows
    start on the previous scan's flow points and end on this scan's nearest flow point
    (brute force here, a KD-tree in the estimator)."""
    pytest.importorskip("rerun")
    raw = REAL / "kitti-raw-2011_09_26-sample"
    scans = sorted((raw / "velodyne_points" / "data").glob("*.bin"))[:3]
    if len(scans) < 3:
        pytest.skip("real KITTI scans not present")
    root = tmp_path / "root"
    for frame, scan in enumerate(scans):
        path = kitti.velodyne_path(root, "0000", frame)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.symlink_to(scan.resolve())
    kitti.calib_path(root, "0000").parent.mkdir(parents=True)
    kitti.calib_path(root, "0000").symlink_to((raw / "calib.txt").resolve())
    out = tmp_path / "real.rrd"
    assert main(["view", "--data", str(root), "--flow", "nn", "--max-arrows", "300",
                 "--save", str(out), "--quiet"]) == 0
    recording = _read(out)
    counts = {f: len(c["Points3D:positions"]) for f, c in recording["/world/ego/scan"].items()}
    assert counts == {f: scan.stat().st_size // 16 for f, scan in enumerate(scans)}
    calib = kitti.read_calib(kitti.calib_path(root, "0000"))
    clouds = [preprocess.flow_input_points(kitti.read_velodyne(s),
                                           preprocess.camera_half_fov_deg(calib))
              for s in scans]
    for frame in (1, 2):
        cells = recording["/world/ego/flow"][frame]
        origins = np.array(cells["Arrows3D:origins"], np.float64)
        vectors = np.array(cells["Arrows3D:vectors"], np.float64)
        assert len(origins) == 300
        prev, this = clouds[frame - 1], clouds[frame]
        assert _squared_distances(origins, prev).min(axis=1).max() < 1e-8
        nearest = this[_squared_distances(origins, this).argmin(axis=1)]
        np.testing.assert_allclose(origins + vectors, nearest, atol=1e-4)


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """All pairwise squared distances, brute force: |a|^2 - 2 a.b + |b|^2 (float64)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return (a ** 2).sum(1)[:, None] - 2 * a @ b.T + (b ** 2).sum(1)[None]


def test_results_of_another_root_with_the_same_sequence_warn(run, tmp_path, capsys):
    pytest.importorskip("rerun")
    import shutil

    root, results, _ = run
    moved = tmp_path / "moved"
    shutil.copytree(root, moved, ignore=shutil.ignore_patterns("cache"))
    assert _view(moved, [results["ab3dmot"]], "--frames", "0:2", "--save",
                 tmp_path / "v.rrd") == 0
    err = capsys.readouterr().err
    assert "warning: --results" in err and "run.json says it tracked" in err


def test_flow_colouring_paints_exactly_the_points_flowmot_used(run, tmp_path):
    """``--colour flow``: a scan's flow points get a colour, the rest the no-value grey;
    the last frame (no next pair) is all grey."""
    pytest.importorskip("rerun")
    root, results, _ = run
    out = tmp_path / "flow.rrd"
    assert _view(root, results.values(), "--colour", "flow", "--save", out) == 0
    scans = _read(out)["/world/ego/scan"]
    grey = (110 << 24) | (110 << 16) | (110 << 8) | 255
    calib = kitti.read_calib(kitti.calib_path(root, "0000"))
    for frame in (0, 4, FRAMES - 1):
        xyz = kitti.read_velodyne(kitti.velodyne_path(root, "0000", frame))
        used = len(preprocess.flow_input_points(xyz, preprocess.camera_half_fov_deg(calib)))
        coloured = sum(c != grey for c in scans[frame]["Points3D:colors"])
        assert coloured == (used if frame < FRAMES - 1 else 0) and len(xyz) > used > 0


def test_trails_are_the_past_centres_of_each_tracklet(run, recording):
    """A trail ends at the tracklet's box (world frame: the ego pose applied) and holds its
    centres of the frames before, at most 20."""
    root, results, _ = run
    poses = kitti.KittiSequence(root, "0000", load_points=False).poses_world_lidar
    tracks, trails = (recording[f"/world/{k}/flowmot"] for k in ("ego/tracks", "trails"))
    centres_world: dict = defaultdict(list)
    for frame in range(FRAMES):
        boxes = tracks[frame]
        centres = np.array(boxes["Boxes3D:centers"], np.float64).reshape(-1, 3)
        world = centres @ poses[frame][:3, :3].T + poses[frame][:3, 3]
        for track_id, centre in zip(boxes["track_id"], world, strict=True):
            centres_world[track_id].append(centre)
        for track_id, strip in zip(trails[frame]["track_id"],
                                   trails[frame]["LineStrips3D:strips"], strict=True):
            np.testing.assert_allclose(strip, centres_world[track_id][-20:], atol=1e-3)
    assert sum(len(c["track_id"]) for c in trails.values()) > 10


def test_downsampling_keeps_every_nth_frame_and_a_subset_of_each_scan(run, tmp_path):
    pytest.importorskip("rerun")
    root, results, _ = run
    out = tmp_path / "small.rrd"
    assert _view(root, results.values(), "--every", "3", "--max-points", "500",
                 "--max-arrows", "50", "--save", out) == 0
    recording = _read(out)
    scans = recording["/world/ego/scan"]
    assert sorted(scans) == [0, 3, 6, 9]
    for frame, cells in scans.items():
        points = np.array(cells["Points3D:positions"])
        full = kitti.read_velodyne(kitti.velodyne_path(root, "0000", frame))[:, :3]
        assert len(points) == 500 < len(full)
        assert _squared_distances(points, full).min(axis=1).max() < 1e-8
    arrows = recording["/world/ego/flow"]
    assert [len(arrows[f].get("Arrows3D:vectors") or []) for f in (0, 3, 6, 9)] == \
        [0, 50, 50, 50]


def test_rerun_itself_verifies_the_file(run, tmp_path):
    """``rerun rrd verify`` (the viewer's own loader) reads every message of the file."""
    pytest.importorskip("rerun")
    executable = Path(sys.executable).parent / "rerun"  # rerun-sdk's viewer, beside python
    if not executable.is_file():
        pytest.skip("no rerun executable beside the Python interpreter")
    root, results, _ = run
    out = tmp_path / "v.rrd"
    assert _view(root, results.values(), "--frames", "0:3", "--save", out) == 0
    done = subprocess.run([str(executable), "rrd", "verify", str(out)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and "verified without error" in done.stdout + done.stderr
