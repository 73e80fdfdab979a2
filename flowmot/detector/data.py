"""Roots in, arrays out (and back): the file edge of ``detector-stats``, ``fit-detector``
and ``flowmot detect``.

A root is either our layout (``<root>/training/label_02``, ``training/calib``) or a bare
KITTI tracking label folder with ``label_02/`` and ``calib/`` directly under it (as
``shared/data/kitti-tracking-train-labels``): :func:`root_subset` tells which. Detections
are read from (and replayed detections written to) ``<det_root>/detection/<name>_<Cat>_<split>/``,
where ``det_root`` defaults to the root itself, so a read-only label root can be replayed
into a folder of its own.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flowmot import kitti
from flowmot.detector.model import DetectorModel
from flowmot.detector.stats import SequenceBoxes
from flowmot.errors import InputError, KittiFormatError

# The types a KITTI tracking label may carry.
KITTI_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc",
               "DontCare")


def root_subset(root: str | Path) -> str:
    """``"training"`` for our layout, ``""`` for a root holding ``label_02/`` itself."""
    root = Path(root)
    if (root / "training" / "label_02").is_dir():
        return "training"
    if (root / "label_02").is_dir() and (root / "calib").is_dir():
        return ""
    raise InputError("no training/label_02 (nor label_02/ and calib/) under the root", root)


def root_sequences(root: str | Path, split: str) -> list[str]:
    """Sequences of ``split`` that have a label file (KITTI's standard split without a split
    file; ``all`` = every label file)."""
    subset = root_subset(root)
    present = sorted(p.stem for p in (Path(root) / subset / "label_02").glob("*.txt"))
    wanted = present if split == "all" else kitti.split_sequences(root, split)
    found = [s for s in wanted if s in present]
    if not found:
        raise InputError(f"no label files for the {split!r} split", Path(root) / subset)
    return found


def _line_of(path: Path, index: int) -> int | None:
    lines = [i + 1 for i, t in enumerate(path.read_text(encoding="utf-8").splitlines())
             if t.strip()]
    return lines[index] if index < len(lines) else None


def read_labels(root: str | Path, seq: str) -> tuple[kitti.KittiSequence, kitti.TrackingRows]:
    """A sequence's reader (labels, calib, frame count; no points) and its checked label rows
    without DontCare."""
    subset = root_subset(root)
    sequence = kitti.KittiSequence(root, seq, load_points=False, subset=subset)
    path = kitti.label_path(root, seq, subset)
    rows = sequence.labels if sequence.labels is not None else kitti.TrackingRows.empty()
    unknown = np.flatnonzero([t not in KITTI_TYPES for t in rows.type])
    if len(unknown):
        raise KittiFormatError(f"unknown type {rows.type[unknown[0]]!r} (KITTI types: "
                               f"{', '.join(KITTI_TYPES)})", path, _line_of(path, unknown[0]))
    real = ~rows.dontcare_mask()
    bad = np.flatnonzero(real & (rows.dims_hwl <= 0).any(axis=1))
    if len(bad):
        raise KittiFormatError("box size h, w, l must be positive", path, _line_of(path, bad[0]))
    return sequence, rows.select(real)


def read_sequence_detections(det_root: str | Path, name: str, category: str, split: str,
                             seq: str, n_frames: int) -> kitti.Detections:
    """A sequence's detections of one category, frames and sizes checked; from
    ``NAME_<Category>_<split>``, else the one ``NAME_<Category>_*`` folder holding the
    sequence."""
    path = kitti.detection_path(det_root, kitti.detection_folder_name(name, category, split), seq)
    if not path.is_file():  # e.g. --split all on a simulated root: the sequence's own split
        held = sorted(Path(det_root).glob(f"detection/{name}_{category}_*/{seq}.txt"))
        path = held[0] if len(held) == 1 else path
    everything = kitti.read_detections(path)
    bad = np.flatnonzero((everything.frame < 0) | (everything.frame >= n_frames))
    if len(bad):
        raise KittiFormatError(f"frame {int(everything.frame[bad[0]])} is not in the sequence, "
                               f"whose frames are 0..{n_frames - 1}", path, _line_of(path, bad[0]))
    bad = np.flatnonzero((everything.dims_hwl <= 0).any(axis=1))
    if len(bad):
        raise KittiFormatError("box size h, w, l must be positive", path, _line_of(path, bad[0]))
    return everything.of_type(category)


def sequence_boxes(sequence: kitti.KittiSequence, labels: kitti.TrackingRows,
                   dets: kitti.Detections) -> SequenceBoxes:
    """One category's labels and detections of a sequence as LiDAR-frame arrays."""
    return SequenceBoxes(
        n_frames=sequence.n_frames, label_frame=labels.frame, label_track=labels.track_id,
        label_boxes=labels.boxes_lidar(sequence.calib), occluded=labels.occluded,
        truncated=labels.truncated, det_frame=dets.frame,
        det_boxes=dets.boxes_lidar(sequence.calib), det_score=dets.score)


def load_category(root: str | Path, category: str, split: str, detections: str,
                  det_root: str | Path | None = None) -> list[SequenceBoxes]:
    """Labels and detections of one category, per sequence of the split (LiDAR frame)."""
    out = []
    for seq in root_sequences(root, split):
        sequence, rows = read_labels(root, seq)
        labels = rows.of_types(category)
        dets = read_sequence_detections(root if det_root is None else det_root, detections,
                                        category, split, seq, sequence.n_frames)
        out.append(sequence_boxes(sequence, labels, dets))
    return out


def iter_label_frames(sequence: kitti.KittiSequence, rows: kitti.TrackingRows
                      ) -> Iterator[tuple[int, np.ndarray, list[str], np.ndarray, np.ndarray,
                                          np.ndarray]]:
    """(frame, LiDAR boxes, types, track ids, occluded, truncated) of every frame, in order."""
    boxes = rows.boxes_lidar(sequence.calib)
    order = np.argsort(rows.frame, kind="stable")
    starts = np.searchsorted(rows.frame[order], np.arange(sequence.n_frames + 1))
    for f in range(sequence.n_frames):
        idx = order[starts[f]:starts[f + 1]]
        yield (f, boxes[idx], [rows.type[i] for i in idx], rows.track_id[idx],
               rows.occluded[idx], rows.truncated[idx])


def replay_sequence(root: str | Path, seq: str, spec: str | DetectorModel, seed: int,
                    labels: tuple[kitti.KittiSequence, kitti.TrackingRows] | None = None
                    ) -> kitti.Detections:
    """Run the detector ``spec`` over a sequence's labels; visibility from the labels'
    occluded / truncated fields and range. Detections kept in the camera view."""
    from flowmot.datasets.labels import in_camera_view
    from flowmot.detector import make_detector

    sequence, rows = read_labels(root, seq) if labels is None else labels
    state = np.random.SeedSequence([int(seed), int(seq) if seq.isdigit() else 0])
    detector = make_detector(spec, seed=int(state.generate_state(1)[0]))
    frames, boxes_out, cats, scores = [], [], [], []
    for frame, boxes, types, ids, occluded, truncated in iter_label_frames(sequence, rows):
        dets = detector.detect(boxes, types, None, ids, occluded=occluded, truncated=truncated)
        frames.append(np.full(len(dets), frame))
        boxes_out.append(dets.boxes)
        cats += dets.categories
        scores.append(dets.scores)
    if not cats:
        return kitti.Detections.empty()
    boxes_all = np.concatenate(boxes_out)
    _, visible = in_camera_view(boxes_all, sequence.calib)
    return kitti.Detections.from_lidar_boxes(
        np.concatenate(frames)[visible], [c for c, v in zip(cats, visible, strict=True) if v],
        boxes_all[visible], np.concatenate(scores)[visible], sequence.calib)


def replay_root(root: str | Path, spec: str, name: str, split: str, out_root: str | Path,
                seed: int = 0, progress: bool = True) -> list[str]:
    """Replay over every sequence of the split into ``out_root/detection/<name>_<Cat>_<split>``.

    Returns:
        The sequences written.
    """
    from tqdm import tqdm

    from flowmot.detector import DETECTED_CATEGORIES, DETECTORS, is_model_file

    if not is_model_file(spec) and not DETECTORS.entry(spec).replays_labels:
        raise InputError(f"detector {spec!r} needs LiDAR point counts and cannot replay on "
                         f"labels; use one of {', '.join(DETECTORS.names(replays_labels=True))} "
                         f"or a model JSON")
    sequences = root_sequences(root, split)
    for seq in tqdm(sequences, desc="replay", unit="seq", disable=not progress):
        dets = replay_sequence(root, seq, spec, seed)
        for category in DETECTED_CATEGORIES:
            folder = kitti.detection_folder_name(name, category, split)
            path = kitti.detection_path(out_root, folder, seq)
            path.parent.mkdir(parents=True, exist_ok=True)
            kitti.write_detections(path, dets.of_type(category))
    return sequences


def replayed_boxes(root: str | Path, spec: str | DetectorModel, category: str, split: str,
                   seed: int = 0) -> list[SequenceBoxes]:
    """:func:`load_category` of an in-memory replay (no files written)."""
    out = []
    for seq in root_sequences(root, split):
        sequence, rows = read_labels(root, seq)
        labels = rows.of_types(category)
        dets = replay_sequence(root, seq, spec, seed, (sequence, rows)).of_type(category)
        out.append(sequence_boxes(sequence, labels, dets))
    return out
