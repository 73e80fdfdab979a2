"""A simulated dataset root: ownership, per-sequence atomicity, splits and README.

- ``<root>/flowmot_dataset.json`` marks a root as ours and records the
  settings. A non-empty folder without it, or with other settings, is refused
  (never mix datasets).
- Each sequence is written under ``<root>/.flowmot/partial/SSSS/`` and, once
  complete, its pieces are renamed into place and
  ``<root>/.flowmot/complete/SSSS`` is written last. A re-run skips complete
  sequences and redoes the others (leftover pieces of an interrupted
  sequence are removed first). A crash or a full disk therefore never leaves
  a sequence that looks complete.
- ``splits/{train,val}.txt`` and ``README`` are written after all sequences.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from flowmot.backends import Backend, run_tasks
from flowmot.datasets.export import (
    SimulationSettings,
    sequence_name,
    simulate_sequence,
    split_of,
)
from flowmot.errors import FlowMOTError, InputError

MARKER = "flowmot_dataset.json"
FORMAT = "flowmot-simulate-1"
STATE = ".flowmot"


def sequence_pieces(seq: str, settings: SimulationSettings) -> list[str]:
    """Paths (relative to the root) of everything one sequence owns."""
    from flowmot.detect import DETECTED_CATEGORIES
    from flowmot.kitti import detection_folder_name
    from flowmot.kitti import layout as kl

    split = split_of(int(seq), settings.val_fraction)
    here = Path()
    pieces = [kl.velodyne_dir(here, seq), kl.calib_path(here, seq), kl.label_path(here, seq),
              kl.oxts_path(here, seq), kl.scene_flow_path(here, seq, 0).parent]
    pieces += [kl.detection_path(here, detection_folder_name(settings.detector, c, split), seq)
               for c in DETECTED_CATEGORIES]
    return [str(p) for p in pieces]


def claim_root(root: Path, settings: SimulationSettings) -> None:
    """Create ``root`` or check that it is a dataset of ours made with the same settings.

    Raises:
        InputError: ``root`` is a file, holds something else, or was made with
            other settings.
    """
    if root.exists() and not root.is_dir():
        raise InputError("output exists and is not a folder", root)
    marker = root / MARKER
    wanted = {"format": FORMAT, "settings": settings.as_dict()}
    if marker.is_file():
        try:
            found = json.loads(marker.read_text())
        except (OSError, ValueError):
            raise InputError("unreadable dataset marker; delete the folder or pick another --out",
                             marker) from None
        if found != json.loads(json.dumps(wanted)):
            old = found.get("settings", {}) if isinstance(found, dict) else {}
            diffs = [f"{k} {old.get(k)!r} -> {v!r}" for k, v in wanted["settings"].items()
                     if old.get(k) != json.loads(json.dumps(v))]
            raise InputError("holds a dataset made with other settings ("
                             + ", ".join(diffs or ["format"]) + "); pick another --out", root)
        return
    if root.is_dir() and any(root.iterdir()):
        raise InputError("folder is not empty and is not a flowmot simulate dataset; "
                         "refusing to mix (pick an empty or new --out)", root)
    root.mkdir(parents=True, exist_ok=True)
    _write_text(marker, json.dumps(wanted, indent=2, sort_keys=True) + "\n")


def is_complete(root: Path, seq: str) -> bool:
    return (root / STATE / "complete" / seq).is_file()


def run_sequence(root: Path, index: int, settings: SimulationSettings,
                 progress: Callable[[int], None] | None = None) -> str:
    """Simulate one sequence into ``root`` atomically (see module doc); returns its id."""
    seq = sequence_name(index)
    if is_complete(root, seq):
        return seq
    for piece in sequence_pieces(seq, settings):  # leftovers of an interrupted run
        _remove(root / piece)
    partial = root / STATE / "partial" / seq
    _remove(partial)
    try:
        attempt = simulate_sequence(partial, index, settings, progress)
        for piece in sequence_pieces(seq, settings):
            target = root / piece
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(partial / piece, target)
        (root / STATE / "complete").mkdir(parents=True, exist_ok=True)
        _write_text(root / STATE / "complete" / seq, f"complete, episode attempt {attempt}\n")
    except OSError as error:
        if error.errno == errno.ENOSPC:
            raise FlowMOTError(f"{root}: disk full while writing sequence {seq}; it is left "
                               "incomplete and will be redone by the next run") from None
        raise
    _remove(partial)
    return seq


def finish_root(root: Path, settings: SimulationSettings, command: str) -> None:
    """Write ``splits/`` and ``README`` once every sequence is complete."""
    from flowmot.kitti import write_split_file
    from flowmot.kitti.layout import split_path

    names = [sequence_name(i) for i in range(settings.sequences)]
    for split in ("train", "val"):
        chosen = [s for i, s in enumerate(names) if split_of(i, settings.val_fraction) == split]
        split_path(root, split).parent.mkdir(exist_ok=True)
        write_split_file(split_path(root, split), chosen)
    _write_text(root / "README", readme_text(settings, command))
    _remove(root / STATE / "partial")


def readme_text(settings: SimulationSettings, command: str) -> str:
    """The root's README: how it was made and what is where."""
    cfg = json.dumps(settings.as_dict(), indent=2, sort_keys=True)
    return f"""Simulated LiDAR tracking dataset (flowmot simulate)

Command: {command}
Seed: {settings.seed}
Settings:
{cfg}

Layout (KITTI tracking, see the project's docs/simulation.md):
  training/velodyne/SSSS/FFFFFF.bin  x y z intensity, float32, LiDAR frame
  training/calib/SSSS.txt            virtual camera rig (KITTI intrinsics and offsets)
  training/label_02/SSSS.txt         objects in the camera view with LiDAR points
  training/oxts/SSSS.txt             ego poses (geodetic origin 49.011 N 8.4237 E)
  scene_flow/SSSS/FFFFFF.npz         pos1, pos2, flow (F -> F+1), instance1/2, ground1/2
  detection/{settings.detector}_<Category>_<split>/SSSS.txt  simulated detections (AB3DMOT)
  splits/train.txt, splits/val.txt   sequence ids of each split
The same command and seed give byte-identical files.
"""


def _write_text(path: Path, text: str) -> None:
    from flowmot.io import atomic_write_text

    atomic_write_text(path, text)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def simulate_dataset(root: str | os.PathLike[str], settings: SimulationSettings,
                     workers: int = 1, command: str = "", show_progress: bool = True,
                     backend: Backend | None = None) -> list[str]:
    """Simulate every sequence of ``settings`` into ``root``; returns the sequence ids.

    Args:
        root: output folder (created; refused if it holds something else).
        settings: what to simulate.
        workers: parallel processes (one sequence each at a time); ignored when
            ``backend`` is given.
        command: the command line, recorded in the README.
        show_progress: a tqdm bar counting frames.
        backend: where the sequences run (:mod:`flowmot.backends`); default a local pool
            of ``workers`` processes. The bytes written do not depend on it.
    """
    from tqdm import tqdm

    root = Path(root)
    backend = backend or Backend("local", workers)
    _check_settings(settings, backend.workers)
    claim_root(root, settings)
    todo = [i for i in range(settings.sequences) if not is_complete(root, sequence_name(i))]
    total = len(todo) * settings.frames
    with tqdm(total=total, unit="frame", desc="simulate", disable=not show_progress) as bar:
        if backend.name == "local" and (backend.workers <= 1 or len(todo) <= 1):
            for index in todo:
                run_sequence(root, index, settings, bar.update)
        else:  # progress counts finished sequences
            run_tasks(_worker, [(str(root), i, settings) for i in todo], backend,
                      on_done=lambda index, seq: bar.update(settings.frames))
    finish_root(root, settings, command)
    return [sequence_name(i) for i in range(settings.sequences)]


def _worker(root: str, index: int, settings: SimulationSettings) -> str:
    """One sequence, in a pool or Ray worker (a module-level function, so it pickles)."""
    return run_sequence(Path(root), index, settings, lambda frames: None)


def _check_settings(settings: SimulationSettings, workers: int) -> None:
    from envs.config import env_names, make_config
    from envs.lidar_env import lidar_spec_from_config
    from flowmot.detect import get_preset

    if settings.env not in env_names():
        raise InputError(f"unknown env {settings.env!r}; valid: {', '.join(env_names())}")
    if settings.sequences < 1 or settings.frames < 2:
        raise InputError(f"need at least 1 sequence and 2 frames, got {settings.sequences} "
                         f"sequences of {settings.frames} frames")
    if not (math.isfinite(settings.hz) and settings.hz > 0):
        raise InputError(f"frame rate must be a positive number of Hz, got --hz {settings.hz}")
    if not 0.0 <= settings.val_fraction <= 1.0:
        raise InputError(f"val fraction must be in [0, 1], got {settings.val_fraction}")
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if settings.sequences > 10000:
        raise InputError("at most 10000 sequences (4-digit KITTI ids)")
    get_preset(settings.detector)
    config = make_config(settings.env, settings.env_overrides())  # checks hz, speed, ...
    lidar_spec_from_config(config)
