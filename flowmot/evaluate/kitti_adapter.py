"""KITTI adapter: labels + tracking results -> per-frame records for the metric core.

Reads ``<root>/training/label_02/SSSS.txt`` (and calib, oxts for the frame
count) through :mod:`flowmot.kitti` and ``RESULTS/data/SSSS.txt``, and applies
the KITTI devkit's rules as AB3DMOT's evaluation uses them:

* classes: Car loads Car and Van (neighbour), Pedestrian loads Pedestrian and
  Person_sitting (neighbour; KITTI's ``Person`` rows are dropped, as in the
  original, unless ``person_is_neighbour``), Cyclist loads Cyclist; type names
  match case-insensitively as substrings. Trucks, trams, misc are not loaded.
* ground truth is ignored when truncated > 0, occlusion > 2 or of the
  neighbour class;
* an unmatched tracker box is ignored when of the neighbour class, when its 2D
  height is <= 25 px, or when more than half of its 2D area lies in a DontCare
  box (2D, the post-2020 behaviour).

Similarities are computed once per frame for every loaded box and sliced per
category: 3D IoU from :func:`flowmot.boxes.iou3d`, on the boxes as written
(rectified camera frame, what AB3DMOT's script does; ``iou_frame="camera"``) or
after conversion to the LiDAR frame with the sequence's calibration
(``"lidar"``), or the 2D IoU of the image boxes. Rows keep their file order
within a frame, as the script reads them.

With kept frames (5 Hz runs), ``frame_set="sequence"`` (the script's) scores
every frame of the sequence with ground truth only from the kept frames, so
result rows elsewhere meet no ground truth and the frame count is the
sequence's; ``"kept"`` scores the kept frames only and drops other rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flowmot.errors import InputError, KittiFormatError
from flowmot.evaluate.data import FrameData, SequenceData
from flowmot.evaluate.protocol import SCRIPT, Protocol

CATEGORIES = ("Car", "Pedestrian", "Cyclist")

# The rectified camera frame's own axes written as a LiDAR-style frame (x = z_cam
# forward, y = -x_cam left, z = -y_cam up): a proper rotation, so IoU is unchanged,
# and it lets flowmot.kitti's conversion and flowmot.boxes' IoU work on the boxes
# exactly as written, with no calibration.
_CAMERA_AXES = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class ClassRule:
    """Which KITTI types a category loads: its own and its neighbours (lower case)."""

    name: str
    neighbours: tuple[str, ...] = ()


CLASS_RULES: dict[str, ClassRule] = {
    "Car": ClassRule("car", ("van",)),
    "Pedestrian": ClassRule("pedestrian", ("person_sitting",)),
    "Cyclist": ClassRule("cyclist", ()),
}


@dataclass(frozen=True)
class IgnoreRules:
    """KITTI's ignore parameters (devkit defaults)."""

    max_truncation: int = 0  # ground truth with truncated > this is ignored
    max_occlusion: int = 2  # ground truth with occluded > this is ignored
    min_height: float = 25.0  # [px] unmatched tracker boxes this short or less are ignored
    dontcare_overlap: float = 0.5  # share of a tracker box's 2D area inside a DontCare box
    person_is_neighbour: bool = False  # treat KITTI "Person" like Person_sitting


def class_rule(category: str, rules: IgnoreRules) -> ClassRule:
    """The :class:`ClassRule` of a category name (case-insensitive)."""
    for name, rule in CLASS_RULES.items():
        if name.lower() == category.lower():
            if name == "Pedestrian" and rules.person_is_neighbour:
                return ClassRule(rule.name, rule.neighbours + ("person",))
            return rule
    raise InputError(f"unknown category {category!r}; expected one of {', '.join(CATEGORIES)}")


def iou2d(a: np.ndarray, b: np.ndarray, criterion: str = "union") -> np.ndarray:
    """2D box overlap ``(N, M)`` of ``x1, y1, x2, y2`` boxes, the devkit's way (no +1 px).

    ``criterion="union"`` gives IoU, ``"a"`` the intersection over the area of ``a``.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    w = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    h = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.where((w > 0) & (h > 0), w * h, 0.0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    denom = area_a[:, None] + area_b[None, :] - inter if criterion == "union" else area_a[:, None]
    denom = np.broadcast_to(denom, inter.shape)
    return np.divide(inter, denom, out=np.zeros_like(inter), where=inter > 0)


def boxes_camera_axes(rows) -> np.ndarray:
    """``(N, 7)`` boxes of KITTI rows in the rectified camera frame's own axes.

    The same boxes AB3DMOT's script intersects (bird's-eye view in camera x-z,
    height along camera y), in :mod:`flowmot.boxes`' layout: IoU between them
    equals the script's camera-frame IoU to round-off.
    """
    from flowmot.kitti import Calib
    from flowmot.kitti.convert import camera_boxes_to_lidar

    axes = Calib(P2=np.eye(3, 4), R_rect=np.eye(3), Tr_velo_cam=_CAMERA_AXES)
    return camera_boxes_to_lidar(rows.dims_hwl, rows.location, rows.rotation_y, axes)


def frame_iou3d(
    gt_boxes: np.ndarray, trk_boxes: np.ndarray, gt_slices: list[slice], trk_slices: list[slice]
) -> list[np.ndarray]:
    """Each frame's 3D IoU matrix ``(G_f, T_f)``, as :func:`flowmot.boxes.iou3d` gives it.

    Computed for every frame at once: the within-frame pairs are listed and their
    IoU computed in one :func:`flowmot.boxes.iou3d_pairs` call (a per-frame call
    costs more in overhead than in arithmetic), then cut into the matrices.
    """
    from flowmot.boxes import as_boxes, iou3d_pairs

    a, b = as_boxes(gt_boxes, "ground-truth boxes"), as_boxes(trk_boxes, "result boxes")
    g_lo = np.array([s.start for s in gt_slices], np.int64)
    n_g = np.array([s.stop - s.start for s in gt_slices], np.int64)
    t_lo = np.array([s.start for s in trk_slices], np.int64)
    n_t = np.array([s.stop - s.start for s in trk_slices], np.int64)
    n_pair = n_g * n_t
    start = np.cumsum(n_pair) - n_pair
    frame = np.repeat(np.arange(len(gt_slices)), n_pair)
    k = np.arange(int(n_pair.sum())) - start[frame]  # row-major within each frame's block
    cols = np.maximum(n_t[frame], 1)
    pg, pt = g_lo[frame] + k // cols, t_lo[frame] + k % cols
    flat = iou3d_pairs(a[pg], b[pt]) if len(pg) else np.zeros(0)
    return [flat[o:o + g * t].reshape(g, t)
            for o, g, t in zip(start.tolist(), n_g.tolist(), n_t.tolist(), strict=True)]


def _type_masks(types: list[str], rule: ClassRule) -> tuple[np.ndarray, np.ndarray]:
    lower = [t.lower() for t in types]
    # substring match as the original ("car" is also inside "dontcare": excluded)
    own = np.array([rule.name in t and t != "dontcare" for t in lower], dtype=bool)
    neighbour = np.array(
        [any(n in t for n in rule.neighbours) for t in lower], dtype=bool
    ) & ~own
    return own, neighbour


def _line_numbers(path: Path) -> np.ndarray:
    """1-based line number of each data row (non-blank line) of a text file."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return np.array([i + 1 for i, t in enumerate(lines) if t.strip()], dtype=np.int64)


@dataclass
class LoadedSequence:
    """Everything the adapter needs of one sequence, all categories at once.

    Ground-truth rows exclude DontCare; tracker rows exclude id -1. Rows are
    grouped per evaluated frame through ``*_slices``.
    """

    name: str
    frame_ids: np.ndarray
    gt_types: list[str]
    gt_ids: np.ndarray
    gt_truncated: np.ndarray
    gt_occluded: np.ndarray
    trk_types: list[str]
    trk_ids: np.ndarray
    trk_scores: np.ndarray
    trk_height: np.ndarray
    trk_dontcare: np.ndarray  # largest share of the box's 2D area inside a DontCare box
    gt_slices: list[slice]
    trk_slices: list[slice]
    similarity: list[np.ndarray]
    notes: list[str] = field(default_factory=list)

    def category(self, category: str, rules: IgnoreRules = IgnoreRules()) -> SequenceData:
        """Per-frame records of one category (see module doc for the rules)."""
        rule = class_rule(category, rules)
        g_own, g_nb = _type_masks(self.gt_types, rule)
        t_own, t_nb = _type_masks(self.trk_types, rule)
        g_load, t_load = g_own | g_nb, t_own | t_nb
        g_ign = (
            (self.gt_truncated > rules.max_truncation)
            | (self.gt_occluded > rules.max_occlusion)
            | g_nb
        )
        t_ign = t_nb | (self.trk_height <= rules.min_height) | (
            self.trk_dontcare > rules.dontcare_overlap
        )
        frames = []
        for gs, ts, sim in zip(self.gt_slices, self.trk_slices, self.similarity, strict=True):
            gi = np.flatnonzero(g_load[gs])
            ti = np.flatnonzero(t_load[ts])
            g_abs, t_abs = gi + gs.start, ti + ts.start
            frames.append(FrameData(
                gt_ids=self.gt_ids[g_abs], gt_ignored=g_ign[g_abs],
                tracker_ids=self.trk_ids[t_abs], tracker_scores=self.trk_scores[t_abs],
                tracker_ignorable=t_ign[t_abs], similarity=sim[np.ix_(gi, ti)],
            ))
        return SequenceData(self.name, frames, [int(f) for f in self.frame_ids])

    def has_tracks(self, category: str, rules: IgnoreRules = IgnoreRules()) -> bool:
        """Whether any tracker row of the category (its own class) is evaluated."""
        own, _ = _type_masks(self.trk_types, class_rule(category, rules))
        in_frames = np.zeros(len(own), bool)
        for ts in self.trk_slices:
            in_frames[ts] = True
        return bool((own & in_frames).any())


def _check_rows(rows, path: Path, n_frames: int, metric: str, results: bool = False) -> None:
    """Reject what would silently change the numbers, naming the file and line.

    Rows outside the sequence, duplicate (frame, id) pairs, unknown object types in
    results (labels are checked on reading), inverted 2D boxes, and for 3D boxes a
    non-positive size or a location beyond ``MAX_ABS_COORDINATE_M`` (no sensor sees
    that far; such a row is a corrupt file, not an object).
    """
    from flowmot.kitti import LABEL_TYPES
    from flowmot.kitti.velodyne import MAX_ABS_COORDINATE_M

    lines = None

    def fail(index: int, message: str):
        nonlocal lines
        lines = _line_numbers(path) if lines is None else lines
        line = int(lines[index]) if index < len(lines) else None
        raise KittiFormatError(message, path, line)

    bad = np.flatnonzero((rows.frame < 0) | (rows.frame >= n_frames))
    if len(bad):
        fail(int(bad[0]), f"frame {int(rows.frame[bad[0]])} is not in the sequence, whose "
                          f"frames are 0..{n_frames - 1}")
    keyed = np.flatnonzero(rows.track_id >= 0)
    order = np.lexsort((rows.track_id[keyed], rows.frame[keyed]))
    same = ((rows.frame[keyed][order][1:] == rows.frame[keyed][order][:-1])
            & (rows.track_id[keyed][order][1:] == rows.track_id[keyed][order][:-1]))
    dup = np.flatnonzero(same)
    if len(dup):
        index = int(keyed[order[dup[0] + 1]])
        fail(index, f"duplicate (frame, id) pair ({int(rows.frame[index])}, "
                    f"{int(rows.track_id[index])})")
    if results:
        unknown = [k for k, name in enumerate(rows.type) if name not in LABEL_TYPES]
        if unknown:
            fail(unknown[0], f"unknown object type {rows.type[unknown[0]]!r} ({len(unknown)} "
                             f"rows); KITTI types: {', '.join(sorted(LABEL_TYPES))}")
    bbox = rows.bbox
    bad = np.flatnonzero((bbox[:, 2] < bbox[:, 0]) | (bbox[:, 3] < bbox[:, 1]))
    if len(bad):
        fail(int(bad[0]), "2D box is inverted (need x1 <= x2 and y1 <= y2)")
    if metric == "3d":
        real = rows.track_id >= 0
        bad = np.flatnonzero((rows.dims_hwl <= 0).any(axis=1) & real)
        if len(bad):
            fail(int(bad[0]), "box size h, w, l must be positive for 3D evaluation")
        bad = np.flatnonzero((np.abs(rows.location) > MAX_ABS_COORDINATE_M).any(axis=1) & real)
        if len(bad):
            fail(int(bad[0]), f"location {rows.location[bad[0]].tolist()} lies beyond "
                              f"{MAX_ABS_COORDINATE_M:g} m")


def _read_results(path: Path, sequence: str, allow_missing_scores: bool,
                  notes: list[str]):
    """The results file's rows, every score 1 where the column is missing (if allowed)."""
    from flowmot.kitti import read_tracking

    results = read_tracking(path)
    if results.score is None:
        if len(results) and not allow_missing_scores:
            raise KittiFormatError(
                "results have 17 columns, the score column is missing (the recall sweep "
                "needs scores; --allow-missing-scores evaluates with every score 1)",
                path, 1,
            )
        results.score = np.ones(len(results))
        if len(results):
            notes.append(f"{sequence}: no score column, every score taken as 1")
    return results


def _kept_frames(frame_ids: np.ndarray | None, keep_every: int, n_frames: int,
                 sequence: str) -> np.ndarray:
    """The frames whose ground truth is scored (every ``keep_every``-th by default)."""
    if frame_ids is None:
        return np.arange(0, n_frames, int(keep_every))
    kept = np.unique(np.asarray(frame_ids, dtype=np.int64))
    if len(kept) and (kept[0] < 0 or kept[-1] >= n_frames):
        bad = int(kept[-1] if kept[-1] >= n_frames else kept[0])
        raise InputError(f"kept frame {bad} is not in sequence {sequence} (0..{n_frames - 1})")
    return kept


def _evaluated_frames(kept: np.ndarray, n_frames: int, results, protocol: Protocol,
                      sequence: str, notes: list[str]):
    """The evaluated frames and the result rows scored in them (``frame_set``, module doc)."""
    outside = ~np.isin(results.frame, kept)
    if len(kept) < n_frames and protocol.frame_set == "sequence":
        if outside.any():
            notes.append(f"{sequence}: {int(outside.sum())} result rows outside the kept "
                         "frames scored against no ground truth (--frame-set sequence)")
        return np.arange(n_frames), results
    if outside.any():
        notes.append(f"{sequence}: {int(outside.sum())} result rows outside the "
                     "evaluated frames dropped")
    return kept, results.select(~outside)


def _frame_slices(frame_col: np.ndarray, frames: np.ndarray) -> list[slice]:
    """Row range of each evaluated frame in rows sorted by frame."""
    lo = np.searchsorted(frame_col, frames, side="left")
    hi = np.searchsorted(frame_col, frames, side="right")
    return [slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True)]


def _similarity(gt, results, gt_slices: list[slice], trk_slices: list[slice], metric: str,
                protocol: Protocol, calib) -> list[np.ndarray]:
    """Each frame's similarity matrix: 3D IoU (camera or LiDAR frame) or 2D IoU."""
    if metric == "3d":
        if protocol.iou_frame == "camera":
            gt_boxes, trk_boxes = boxes_camera_axes(gt), boxes_camera_axes(results)
        else:
            gt_boxes, trk_boxes = gt.boxes_lidar(calib), results.boxes_lidar(calib)
        return frame_iou3d(gt_boxes, trk_boxes, gt_slices, trk_slices)
    if metric == "2d":
        return [iou2d(gt.bbox[g], results.bbox[t])
                for g, t in zip(gt_slices, trk_slices, strict=True)]
    raise InputError(f"unknown metric {metric!r}; expected 3d or 2d")


def _dontcare_share(results, dontcare, frames: np.ndarray,
                    trk_slices: list[slice]) -> np.ndarray:
    """Largest share of each result row's 2D box inside a DontCare box of its frame."""
    share = np.zeros(len(results))
    for f, ts in zip(frames, trk_slices, strict=True):
        boxes = dontcare.bbox[dontcare.frame == f]
        if len(boxes) and ts.stop > ts.start:
            share[ts] = iou2d(results.bbox[ts], boxes, criterion="a").max(axis=1)
    return share


def load_sequence(
    root: str | Path,
    sequence: str,
    results_dir: str | Path,
    frame_ids: np.ndarray | None = None,
    metric: str = "3d",
    allow_missing_scores: bool = False,
    keep_every: int = 1,
    protocol: Protocol = SCRIPT,
) -> LoadedSequence:
    """Read one sequence's labels and results and compute its per-frame similarities.

    Args:
        root: KITTI-layout root (``training/label_02``, ``calib``, ``oxts``).
        sequence: sequence id, e.g. ``"0001"``.
        results_dir: the RESULTS folder (``data/SSSS.txt`` inside).
        frame_ids: the frames to evaluate (kept frames); default every frame.
        keep_every: without ``frame_ids``, evaluate frames with id % keep_every == 0.
        metric: ``"3d"`` (3D IoU) or ``"2d"`` (image-box IoU).
        allow_missing_scores: accept 17-column results, every score 1.
        protocol: its ``iou_frame`` and ``frame_set`` act here (module doc).

    Raises:
        KittiFormatError: a missing or malformed file, results for frames the
            sequence lacks, duplicate (frame, id) pairs, missing scores, rows
            :func:`_check_rows` refuses.
    """
    from flowmot.kitti import KittiSequence, label_path, results_path

    seq = KittiSequence(root, sequence, load_points=False)
    labels_file, results_file = label_path(root, seq.sequence), results_path(results_dir,
                                                                              seq.sequence)
    if seq.labels is None:
        raise KittiFormatError("label file not found", labels_file)
    if not results_file.is_file():
        raise KittiFormatError(f"no results for sequence {seq.sequence}", results_file)
    notes: list[str] = []
    results = _read_results(results_file, seq.sequence, allow_missing_scores, notes)
    n_frames = int(seq.n_frames)
    _check_rows(results, results_file, n_frames, metric, results=True)
    _check_rows(seq.labels, labels_file, n_frames, metric)
    negative = results.track_id < 0
    if negative.any():
        notes.append(f"{seq.sequence}: {int(negative.sum())} result rows with id -1 dropped")
    kept = _kept_frames(frame_ids, keep_every, n_frames, seq.sequence)
    frames, results = _evaluated_frames(kept, n_frames, results.select(~negative), protocol,
                                        seq.sequence, notes)
    in_kept = np.isin(seq.labels.frame, kept)
    dc = seq.labels.dontcare_mask()
    gt, dontcare = seq.labels.select(~dc & in_kept), seq.labels.select(dc & in_kept)
    gt = gt.select(np.argsort(gt.frame, kind="stable"))
    results = results.select(np.argsort(results.frame, kind="stable"))
    gt_slices, trk_slices = _frame_slices(gt.frame, frames), _frame_slices(results.frame, frames)
    similarity = _similarity(gt, results, gt_slices, trk_slices, metric, protocol, seq.calib)
    height = np.abs(results.bbox[:, 3] - results.bbox[:, 1])
    short = int(np.count_nonzero(height <= IgnoreRules().min_height))
    if len(results) and short > 0.5 * len(results):
        notes.append(f"{seq.sequence}: {short} of {len(results)} result rows have 2D boxes "
                     "<= 25 px tall (or none): unmatched, they can never count as FP")
    return LoadedSequence(
        name=seq.sequence, frame_ids=frames, gt_types=gt.type, gt_ids=gt.track_id,
        gt_truncated=gt.truncated, gt_occluded=gt.occluded, trk_types=results.type,
        trk_ids=results.track_id, trk_scores=results.score, trk_height=height,
        trk_dontcare=_dontcare_share(results, dontcare, frames, trk_slices),
        gt_slices=gt_slices, trk_slices=trk_slices, similarity=similarity, notes=notes,
    )


def check_result_files(root: str | Path, results_dir: str | Path, sequences: list[str]) -> None:
    """Every evaluated sequence needs a results file; results for unknown sequences are errors.

    Raises:
        InputError: no ``RESULTS/data`` folder, a missing results file, or a
            results file for a sequence without a label file under ``root``.
    """
    from flowmot.kitti import label_path, results_path

    data = results_path(results_dir, "0000").parent
    if not data.is_dir():
        raise InputError("results folder has no data/ sub-folder (expected data/SSSS.txt)",
                         results_dir)
    for path in sorted(data.glob("*.txt")):
        if not label_path(root, path.stem).is_file():
            raise InputError(f"results for sequence {path.stem}, which has no label file "
                             f"{label_path(root, path.stem)}", path)
    for s in sequences:
        if not results_path(results_dir, s).is_file():
            raise InputError(f"no results for sequence {s} of the split",
                             results_path(results_dir, s))
