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

import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowmot import kitti
from flowmot.detector.frame import GroundTruthFrame
from flowmot.detector.model import DetectorModel
from flowmot.detector.stats import SequenceBoxes
from flowmot.errors import InputError, KittiFormatError

# Labels farther than any automotive LiDAR sees (HDL-64E: 120 m) are refused as corrupt [m].
MAX_LABEL_RANGE = 500.0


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
    without DontCare.

    The rows are read by :class:`flowmot.kitti.KittiSequence`, which accepts every type of
    KITTI's devkit (``Person``, ``Tram``, ``Misc``, ``DontCare`` ...) and refuses others.

    Raises:
        KittiFormatError: a box of non-positive size, a duplicate (frame, track id) pair, or
            a box farther than :data:`MAX_LABEL_RANGE` (file and line named).
    """
    subset = root_subset(root)
    sequence = kitti.KittiSequence(root, seq, load_points=False, subset=subset)
    path = kitti.label_path(root, seq, subset)
    rows = sequence.labels if sequence.labels is not None else kitti.TrackingRows.empty()
    real = ~rows.dontcare_mask()
    bad = np.flatnonzero(real & (rows.dims_hwl <= 0).any(axis=1))
    if len(bad):
        raise KittiFormatError("box size h, w, l must be positive", path, _line_of(path, bad[0]))
    bad = np.flatnonzero(real & (np.abs(rows.location) > MAX_LABEL_RANGE).any(axis=1))
    if len(bad):
        raise KittiFormatError(f"box location {rows.location[bad[0]].tolist()} is farther than "
                               f"{MAX_LABEL_RANGE:.0f} m", path, _line_of(path, bad[0]))
    keyed = np.flatnonzero(real & (rows.track_id >= 0))
    key = rows.frame[keyed] * (int(rows.track_id.max(initial=0)) + 1) + rows.track_id[keyed]
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(key[order][1:] == key[order][:-1])
    if len(dup):
        index = int(keyed[order[dup[0] + 1]])
        raise KittiFormatError(f"duplicate (frame, id) pair ({int(rows.frame[index])}, "
                               f"{int(rows.track_id[index])})", path, _line_of(path, index))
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
    from flowmot.detector import make_detector

    sequence, rows = read_labels(root, seq) if labels is None else labels
    state = np.random.SeedSequence([int(seed), int(seq) if seq.isdigit() else 0])
    detector = make_detector(spec, seed=int(state.generate_state(1)[0]))
    frames, boxes_out, cats, scores = [], [], [], []
    for frame, boxes, types, ids, occluded, truncated in iter_label_frames(sequence, rows):
        dets = detector.detect(GroundTruthFrame(boxes, types, ids, occluded=occluded,
                                                truncated=truncated))
        frames.append(np.full(len(dets), frame))
        boxes_out.append(dets.boxes)
        cats += dets.categories
        scores.append(dets.scores)
    if not cats:
        return kitti.Detections.empty()
    boxes_all = np.concatenate(boxes_out)
    _, visible = kitti.image_boxes(boxes_all, sequence.calib)
    return kitti.Detections.from_lidar_boxes(
        np.concatenate(frames)[visible], [c for c, v in zip(cats, visible, strict=True) if v],
        boxes_all[visible], np.concatenate(scores)[visible], sequence.calib)


#: Marker file inside every detection folder ``flowmot detect`` writes: only such folders
#: are replaced by a new replay (a simulated root's own, scan-based ones never are).
REPLAY_MARKER = ".flowmot-detect"


@dataclass(frozen=True)
class ReplayWritten:
    """What :func:`replay_root` wrote: sequences, the categories filed and those the model
    has no parameters for (no folder written)."""

    sequences: list[str]
    categories: list[str]
    missing: list[str]


def _replay_folders(out_root: Path, name: str, split: str, categories: list[str]
                    ) -> dict[str, Path]:
    """Target folder per category; refuses one that exists and was not made by a replay."""
    folders = {}
    for category in categories:
        folder = out_root / "detection" / kitti.detection_folder_name(name, category, split)
        if folder.exists() and not (folder / REPLAY_MARKER).is_file():
            raise InputError("detection folder exists and was not written by flowmot detect "
                             "(simulated or real detections); pick another --name or --out",
                             folder)
        folders[category] = folder
    return folders


def replay_root(root: str | Path, spec: str | DetectorModel, name: str, split: str,
                out_root: str | Path,
                seed: int = 0, progress: bool = True) -> ReplayWritten:
    """Replay over every sequence of the split into ``out_root/detection/<name>_<Cat>_<split>``.

    Every folder is written whole in a hidden staging folder and then put in place, so a
    failure leaves no half-written folder; an existing folder is replaced only if an earlier
    replay made it (:data:`REPLAY_MARKER`).

    Raises:
        InputError: a detector that cannot replay on labels, bad labels, or an existing
            detection folder this command did not make.
    """
    from tqdm import tqdm

    from flowmot.detector import DETECTED_CATEGORIES, DETECTORS, detector_model, is_model_file

    if isinstance(spec, DetectorModel):
        model = spec
    elif not is_model_file(spec) and not DETECTORS.entry(spec).replays_labels:
        raise InputError(f"detector {spec!r} needs LiDAR point counts and cannot replay on "
                         f"labels; use one of {', '.join(DETECTORS.names(replays_labels=True))} "
                         f"or a model JSON")
    else:
        model = detector_model(spec)
    categories = [c for c in DETECTED_CATEGORIES if model is None or c in model.categories]
    missing = [c for c in DETECTED_CATEGORIES if c not in categories]
    folders = _replay_folders(Path(out_root), name, split, categories)
    sequences = root_sequences(root, split)
    staging = {c: f.with_name(f".{f.name}.partial") for c, f in folders.items()}
    try:
        for folder in staging.values():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
        for seq in tqdm(sequences, desc="replay", unit="seq", disable=not progress):
            dets = replay_sequence(root, seq, spec, seed)
            for category, folder in staging.items():
                kitti.write_detections(folder / f"{seq}.txt", dets.of_type(category))
        for category, folder in staging.items():
            (folder / REPLAY_MARKER).write_text(f"{model.name} seed {seed} split {split}\n")
            shutil.rmtree(folders[category], ignore_errors=True)
            folder.rename(folders[category])
    finally:
        for folder in staging.values():
            shutil.rmtree(folder, ignore_errors=True)
    return ReplayWritten(sequences, categories, missing)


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
