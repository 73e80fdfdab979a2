"""Run AB3DMOT's own 2020 tracker (from a local snapshot of its repository) beside ours.

AB3DMOT's code is never copied into this repository (its licence claims derivatives):
``load_v1`` extracts ``AB3DMOT_libs`` of the 2020 tree (commit ``V1_COMMIT``) from a
mirror of ``xinshuoweng/AB3DMOT`` into a temporary folder and imports it there. It needs
``filterpy`` (importable, or installed under the folder named by ``AB3DMOT_FILTERPY``)
and ``numba``; its ``@jit`` functions do not compile under current numba, so they run
as plain Python (``NUMBA_DISABLE_JIT=1``), and one line that numpy 2 refuses is
rewritten in the temporary copy (``_NUMPY2_LINE``). Every helper returns ``None`` when something
is missing, so callers skip.

Both trackers see the same detections: KITTI camera boxes (``h w l x y z ry``, bottom
centre) for AB3DMOT, the same boxes through :func:`flowmot.kitti.camera_boxes_to_lidar`
for ours, whose output goes back through :func:`flowmot.kitti.lidar_boxes_to_camera`
as ``flowmot track`` writes it. AB3DMOT is driven as its ``main.py`` does: one tracker
per sequence, frames from the first to the last frame with a detection.

``python -m tests.track.ab3dmot_v1`` rewrites the committed fixture;
``python -m tests.track.ab3dmot_v1 ../shared/data/kitti-tracking-train-labels`` compares
the two trackers on jittered labels of every sequence there (``NUMBA_DISABLE_JIT=1`` and,
if filterpy is not installed, ``AB3DMOT_FILTERPY=FOLDER``).
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from flowmot import kitti
from flowmot.boxes import wrap_angle
from flowmot.track import AB3DMOTTracker, FrameDetections

MIRROR = Path("/work/.mirror/xinshuoweng+AB3DMOT/repo")
V1_COMMIT = "6cb42d2"  # the 2020 tree (IROS 2020 code, before the 2022 rewrite)
# numpy 2 refuses to assign a list of 1-element arrays to a row; the temporary copy reads
# the same seven numbers as a column slice instead (its only edit)
_NUMPY2_LINE = "trk[:] = [pos[0], pos[1], pos[2], pos[3], pos[4], pos[5], pos[6]]"


def load_v1(mirror: Path = MIRROR):
    """AB3DMOT's 2020 ``AB3DMOT`` and ``KalmanBoxTracker`` classes, or None if unavailable."""
    if not (mirror / "HEAD").exists() and not (mirror / ".git").exists():
        return None
    extra = os.environ.get("AB3DMOT_FILTERPY")
    if extra and extra not in sys.path:
        sys.path.append(extra)
    try:
        importlib.import_module("filterpy.kalman")
        importlib.import_module("numba")
    except ImportError:
        return None
    os.environ["NUMBA_DISABLE_JIT"] = "1"
    target = Path(tempfile.mkdtemp(prefix="ab3dmot-v1-"))
    archive = subprocess.run(["git", "--git-dir", str(mirror), "archive", V1_COMMIT,
                              "AB3DMOT_libs"], capture_output=True, check=False)
    if archive.returncode:
        return None
    subprocess.run(["tar", "-x", "-C", str(target)], input=archive.stdout, check=True)
    model_py = target / "AB3DMOT_libs" / "model.py"
    text = model_py.read_text()
    if _NUMPY2_LINE not in text:
        return None
    model_py.write_text(text.replace(_NUMPY2_LINE, "trk[:] = pos[:7, 0]"))
    sys.path.insert(0, str(target))
    try:
        with warnings.catch_warnings():  # its docstrings hold invalid escapes
            warnings.simplefilter("ignore")
            model = importlib.import_module("AB3DMOT_libs.model")
            kalman_filter = importlib.import_module("AB3DMOT_libs.kalman_filter")
    finally:
        sys.path.remove(str(target))
    return model.AB3DMOT, kalman_filter.KalmanBoxTracker


def jittered_detections(labels: kitti.TrackingRows, category: str, seed: int,
                        keep: float = 0.9) -> kitti.TrackingRows:
    """The label rows of ``category`` with detector-like noise, some dropped, random scores.

    Centre noise 0.15 m, size noise 5 %, heading noise 0.05 rad, ``1 - keep`` of the rows
    dropped: enough that tracks coast, die and are reborn, and that no two boxes coincide.
    """
    rows = labels.select(np.flatnonzero(np.asarray(labels.type) == category))
    rng = np.random.default_rng(seed)
    rows = rows.select(np.flatnonzero(rng.random(len(rows)) < keep))
    n = len(rows)
    location = rows.location + rng.normal(0.0, 0.15, (n, 3))
    dims = rows.dims_hwl * (1.0 + rng.normal(0.0, 0.05, (n, 3)))
    rotation_y = np.asarray(wrap_angle(rows.rotation_y + rng.normal(0.0, 0.05, n)))
    return kitti.TrackingRows(
        frame=rows.frame, track_id=rows.track_id, type=list(rows.type),
        truncated=rows.truncated, occluded=rows.occluded, alpha=rows.alpha, bbox=rows.bbox,
        dims_hwl=dims, location=location, rotation_y=rotation_y,
        score=rng.uniform(-1.0, 10.0, n))


def run_v1(classes, dets: kitti.TrackingRows) -> np.ndarray:
    """AB3DMOT's output rows ``frame, id, h, w, l, x, y, z, ry`` over one sequence."""
    ab3dmot, box_tracker = classes
    box_tracker.count = 0  # ids from 1 per sequence, as ours
    tracker = ab3dmot()
    out = []
    if not len(dets):
        return np.zeros((0, 9))
    for frame in range(int(dets.frame.min()), int(dets.frame.max()) + 1):
        here = np.flatnonzero(dets.frame == frame)
        boxes = np.column_stack([dets.dims_hwl[here], dets.location[here],
                                 dets.rotation_y[here]])
        info = np.column_stack([dets.alpha[here], np.full(len(here), 2.0), dets.bbox[here],
                                dets.score[here]])
        for row in tracker.update({"dets": boxes, "info": info}):
            out.append([frame, row[7], *row[0:7]])
    return np.asarray(out).reshape(-1, 9)


def run_ours(dets: kitti.TrackingRows, calib: kitti.Calib, n_frames: int,
             category: str = "Car") -> np.ndarray:
    """Our output rows ``frame, id, h, w, l, x, y, z, ry`` over frames ``0 .. n_frames-1``."""
    tracker = AB3DMOTTracker()
    boxes_lidar = kitti.camera_boxes_to_lidar(dets.dims_hwl, dets.location, dets.rotation_y,
                                              calib)
    out = []
    for frame in range(n_frames):
        here = np.flatnonzero(dets.frame == frame)
        tracklets = tracker.update(FrameDetections.from_boxes(
            boxes_lidar[here], dets.score[here], category, dets.bbox[here], dets.alpha[here]))
        if not len(tracklets):
            continue
        dims, location, rotation_y, _ = kitti.lidar_boxes_to_camera(tracklets.boxes_lidar,
                                                                    calib)
        for k in range(len(tracklets)):
            out.append([frame, tracklets.track_ids[k], *dims[k], *location[k], rotation_y[k]])
    return np.asarray(out, dtype=np.float64).reshape(-1, 9)


def compare(ours: np.ndarray, theirs: np.ndarray) -> dict:
    """Row-for-row comparison keyed by ``(frame, id)``.

    Returns:
        ``only_ours``/``only_theirs`` (keys), ``after_last`` (our rows after AB3DMOT's
        last frame, which its driver never reaches), and the largest differences of the
        shared rows: ``position`` and ``size`` [m], ``heading`` [rad].
    """
    last = theirs[:, 0].max() if len(theirs) else -1
    key = lambda rows: {(int(r[0]), int(r[1])): r for r in rows}  # noqa: E731
    a, b = key(ours[ours[:, 0] <= last]), key(theirs)
    shared = sorted(set(a) & set(b))
    pa = np.array([a[k] for k in shared]).reshape(-1, 9)
    pb = np.array([b[k] for k in shared]).reshape(-1, 9)
    dh = np.angle(np.exp(1j * (pa[:, 8] - pb[:, 8])))
    return {
        "shared": len(shared), "only_ours": sorted(set(a) - set(b)),
        "only_theirs": sorted(set(b) - set(a)), "after_last": int((ours[:, 0] > last).sum()),
        "position": float(np.abs(pa[:, 5:8] - pb[:, 5:8]).max(initial=0.0)),
        "size": float(np.abs(pa[:, 2:5] - pb[:, 2:5]).max(initial=0.0)),
        "heading": float(np.abs(dh).max(initial=0.0)),
    }


FIXTURE = Path(__file__).parent / "data" / "ab3dmot_v1_synthetic.json"


def synthetic_detections(seed: int = 7, n_frames: int = 40) -> kitti.TrackingRows:
    """A small invented Car scene (no KITTI data) that exercises every rule of AB3DMOT.

    Nothing is detected before frame 3 (AB3DMOT's first frame), four cars enter at
    frames 3, 3, 10 and 20, one turns, one drives towards the camera, detections are
    dropped (coasting, death, rebirth) and some headings are flipped by pi.
    """
    rng = np.random.default_rng(seed)
    starts = [3, 3, 10, 20]
    origin = np.array([[-4.0, 1.7, 10.0], [3.0, 1.6, 25.0], [6.0, 1.8, 8.0], [-2.0, 1.7, 40.0]])
    velocity = np.array([[0.0, 0.0, 0.9], [0.2, 0.0, 0.6], [-0.4, 0.0, 0.5], [0.0, 0.0, -1.0]])
    heading = np.array([-np.pi / 2, -1.3, -2.4, np.pi / 2])
    dims = np.array([[1.5, 1.6, 3.9], [1.4, 1.7, 4.2], [1.6, 1.8, 4.6], [1.5, 1.6, 3.7]])
    rows = []
    for frame in range(n_frames):
        for k, start in enumerate(starts):
            t = frame - start
            if t < 0 or rng.random() < 0.15:
                continue
            turn = 0.03 * t if k == 2 else 0.0
            location = origin[k] + velocity[k] * t + rng.normal(0.0, 0.15, 3)
            ry = heading[k] + turn + rng.normal(0.0, 0.05) + (np.pi if rng.random() < 0.1 else 0)
            rows.append([frame, *(dims[k] * (1 + rng.normal(0.0, 0.05, 3))), *location,
                         float(wrap_angle(ry)), rng.uniform(-1.0, 10.0)])
    rows = np.asarray(rows)
    n = len(rows)
    return kitti.TrackingRows(
        frame=rows[:, 0].astype(np.int64), track_id=np.full(n, -1), type=["Car"] * n,
        truncated=np.zeros(n), occluded=np.zeros(n),
        alpha=np.asarray(kitti.observation_angle(rows[:, 4:7], rows[:, 7])),
        bbox=np.full((n, 4), -1.0), dims_hwl=rows[:, 1:4], location=rows[:, 4:7],
        rotation_y=rows[:, 7], score=rows[:, 8])


def write_fixture() -> None:
    """Write ``FIXTURE``: the synthetic detections and AB3DMOT's 2020 output rows on them."""
    import json

    classes = load_v1()
    if classes is None:
        raise SystemExit(f"needs the AB3DMOT mirror at {MIRROR} and filterpy")
    dets = synthetic_detections()
    expected = run_v1(classes, dets)
    payload = {
        "about": "AB3DMOT 2020 tracker (xinshuoweng/AB3DMOT at " + V1_COMMIT + ", model.py "
                 "AB3DMOT class, driven as its main.py) on synthetic_detections(); written by "
                 "`python -m tests.track.ab3dmot_v1` (tests/track/ab3dmot_v1.py)",
        "detections": np.column_stack([dets.frame, dets.dims_hwl, dets.location,
                                       dets.rotation_y, dets.score]).tolist(),
        "expected_rows": {"columns": "frame id h w l x y z ry", "rows": expected.tolist()},
    }
    FIXTURE.parent.mkdir(exist_ok=True)
    FIXTURE.write_text(json.dumps(payload, indent=None) + "\n")


def compare_on_kitti(labels_root: Path, category: str = "Car") -> None:
    """Print the row-for-row comparison on jittered labels of every sequence under
    ``labels_root`` (``label_02/``, ``calib/``)."""
    classes = load_v1()
    if classes is None:
        raise SystemExit(f"needs the AB3DMOT mirror at {MIRROR} and filterpy")
    total: dict[str, float] = {"shared": 0, "only": 0, "after_last": 0, "position": 0.0,
                               "size": 0.0, "heading": 0.0}
    for label_file in sorted((labels_root / "label_02").glob("*.txt")):
        seq = label_file.stem
        labels = kitti.read_tracking(label_file)
        dets = jittered_detections(labels, category, seed=int(seq))
        result = compare(run_ours(dets, kitti.read_calib(labels_root / "calib" / f"{seq}.txt"),
                                  int(labels.frame.max()) + 1, category),
                         run_v1(classes, dets))
        only = len(result["only_ours"]) + len(result["only_theirs"])
        print(f"{seq}: {result['shared']} shared rows, {only} unshared, "
              f"{result['after_last']} after AB3DMOT's last frame, position "
              f"{result['position']:.1e} m, size {result['size']:.1e} m, heading "
              f"{result['heading']:.1e} rad")
        total["shared"] += result["shared"]
        total["only"] += only
        total["after_last"] += result["after_last"]
        for key in ("position", "size", "heading"):
            total[key] = max(total[key], result[key])
    print("all:", total)


if __name__ == "__main__":
    if len(sys.argv) > 1:  # python -m tests.track.ab3dmot_v1 LABELS_ROOT
        compare_on_kitti(Path(sys.argv[1]))
    else:
        write_fixture()
