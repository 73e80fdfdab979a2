"""Paths of the KITTI tracking layout (docs/architecture.md), in one place.

Readers here and writers elsewhere (``flowmot.datasets.export``, the tracker's
results writer) build paths with these functions so the layout is spelled
once::

    <root>/<subset>/velodyne/SSSS/FFFFFF.bin
    <root>/<subset>/calib/SSSS.txt
    <root>/<subset>/label_02/SSSS.txt
    <root>/<subset>/oxts/SSSS.txt
    <root>/detection/<detector>_<Category>_<split>/SSSS.txt
    <root>/splits/<split>.txt
    <root>/scene_flow/SSSS/FFFFFF.npz          (flow from frame F to F+1)
    RESULTS/data/SSSS.txt                      (tracking results)

``subset`` is ``training`` (default) or ``testing``; sequence ids are
normalised to 4 digits (``1`` -> ``0001``).
"""

from __future__ import annotations

from pathlib import Path

from flowmot.kitti._text import PathLike


def normalise_sequence(name: str | int) -> str:
    """``"1"``, ``1`` or ``"0001"`` -> ``"0001"``; other names are kept as they are."""
    text = str(name).strip()
    return f"{int(text):04d}" if text.isdigit() else text


_seq = normalise_sequence


def velodyne_dir(root: PathLike, seq: str | int, subset: str = "training") -> Path:
    """Folder of a sequence's ``.bin`` scans."""
    return Path(root) / subset / "velodyne" / _seq(seq)


def velodyne_path(root: PathLike, seq: str | int, frame: int, subset: str = "training") -> Path:
    """One scan: ``<root>/<subset>/velodyne/SSSS/FFFFFF.bin``."""
    return velodyne_dir(root, seq, subset) / f"{int(frame):06d}.bin"


def calib_path(root: PathLike, seq: str | int, subset: str = "training") -> Path:
    """``<root>/<subset>/calib/SSSS.txt``."""
    return Path(root) / subset / "calib" / f"{_seq(seq)}.txt"


def label_path(root: PathLike, seq: str | int, subset: str = "training") -> Path:
    """``<root>/<subset>/label_02/SSSS.txt``."""
    return Path(root) / subset / "label_02" / f"{_seq(seq)}.txt"


def oxts_path(root: PathLike, seq: str | int, subset: str = "training") -> Path:
    """``<root>/<subset>/oxts/SSSS.txt``."""
    return Path(root) / subset / "oxts" / f"{_seq(seq)}.txt"


def detection_path(root: PathLike, name: str, seq: str | int) -> Path:
    """``<root>/detection/<name>/SSSS.txt``, name like ``pointrcnn_Car_val``."""
    return Path(root) / "detection" / name / f"{_seq(seq)}.txt"


def split_path(root: PathLike, split: str) -> Path:
    """``<root>/splits/<split>.txt``."""
    return Path(root) / "splits" / f"{split}.txt"


def scene_flow_path(root: PathLike, seq: str | int, frame: int) -> Path:
    """``<root>/scene_flow/SSSS/FFFFFF.npz`` (flow from ``frame`` to ``frame + 1``)."""
    return Path(root) / "scene_flow" / _seq(seq) / f"{int(frame):06d}.npz"


def results_path(results: PathLike, seq: str | int) -> Path:
    """Tracking results of a sequence: ``RESULTS/data/SSSS.txt``."""
    return Path(results) / "data" / f"{_seq(seq)}.txt"
