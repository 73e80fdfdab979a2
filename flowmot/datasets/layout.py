"""A simulated dataset root: ownership, per-sequence atomicity, splits and README.

- ``<root>/flowmot_dataset.json`` marks a root as ours and records the
  settings. A non-empty folder without it, or with other settings, is refused
  (never mix datasets).
- Each sequence is written under ``<root>/.flowmot/partial/SSSS/`` and, once
  complete, its pieces are renamed into place and
  ``<root>/.flowmot/complete/SSSS`` is written last: a JSON manifest of every
  file the sequence owns with its size. A re-run skips sequences whose
  manifest still matches the files (present, same sizes) and redoes the
  others, saying which file was missing or damaged (leftover pieces are
  removed first). A crash or a full disk therefore never leaves a sequence
  that looks complete. Sizes, not hashes: a truncated or deleted file is
  caught without reading gigabytes of scans; a same-size bit flip is not.
- One run at a time writes a root (``.flowmot/lock``, an ``flock`` held by the
  parent); pool workers die with the run that started them
  (:func:`flowmot.backends.die_with_parent`), so a killed run leaves no
  process writing into the root and a re-run cannot race with leftovers.
- ``splits/{train,val}.txt`` and ``README`` are written after all sequences.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path

from flowmot.backends import Backend, run_tasks
from flowmot.datasets.export import (
    SimulationSettings,
    sequence_name,
    simulate_sequence,
    split_of,
)
from flowmot.errors import FlowMOTError, FlowMOTWarning, InputError
from flowmot.io import json_text

MARKER = "flowmot_dataset.json"
FORMAT = "flowmot-simulate-1"
STATE = ".flowmot"


def sequence_pieces(seq: str, settings: SimulationSettings) -> list[str]:
    """Paths (relative to the root) of everything one sequence owns."""
    from flowmot.detector import DETECTED_CATEGORIES, detector_name
    from flowmot.kitti import detection_folder_name
    from flowmot.kitti import layout as kl

    split = split_of(int(seq), settings.val_fraction)
    here = Path()
    pieces = [kl.velodyne_dir(here, seq), kl.calib_path(here, seq), kl.label_path(here, seq),
              kl.oxts_path(here, seq), kl.scene_flow_path(here, seq, 0).parent]
    name = detector_name(settings.detector)
    pieces += [kl.detection_path(here, detection_folder_name(name, c, split), seq)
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
        if found != json.loads(json_text(wanted)):
            old = found.get("settings", {}) if isinstance(found, dict) else {}
            diffs = [f"{k} {old.get(k)!r} -> {v!r}" for k, v in wanted["settings"].items()
                     if old.get(k) != json.loads(json_text(v))]
            raise InputError("holds a dataset made with other settings ("
                             + ", ".join(diffs or ["format"]) + "); pick another --out", root)
        return
    if root.is_dir() and any(root.iterdir()):
        raise InputError("folder is not empty and is not a flowmot simulate dataset; "
                         "refusing to mix (pick an empty or new --out)", root)
    from flowmot.io import make_output_dir, remove_empty_dirs

    created = make_output_dir(root, "--out")
    try:
        _write_text(marker, json_text(wanted, indent=2, sort_keys=True) + "\n")
    except BaseException:
        remove_empty_dirs(created)  # no empty --out left by a failed claim
        raise


def _manifest(root: Path, seq: str, settings: SimulationSettings) -> dict[str, int]:
    """``{relative path: size}`` of every file the sequence owns, as it is on disk now."""
    files = {}
    for piece in sequence_pieces(seq, settings):
        path = root / piece
        found = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in found:
            if file.is_file():
                files[file.relative_to(root).as_posix()] = file.stat().st_size
    return files


def completion_problem(root: Path, seq: str, settings: SimulationSettings) -> str | None:
    """None when ``seq`` is complete and its files match the manifest; else what is wrong."""
    marker = root / STATE / "complete" / seq
    if not marker.is_file():
        return "not complete"
    try:
        manifest = json.loads(marker.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return f"its completion record {marker} has no file manifest"
    for name, size in manifest.items():
        path = root / name
        if not path.is_file():
            return f"{name} is missing"
        if path.stat().st_size != size:
            return f"{name} has {path.stat().st_size} bytes, not {size}"
    extra = set(_manifest(root, seq, settings)) - set(manifest)
    if extra:
        return f"{sorted(extra)[0]} is not in its manifest"
    return None


def is_complete(root: Path, seq: str, settings: SimulationSettings | None = None) -> bool:
    """True when the sequence was finished (and, given ``settings``, its files still match)."""
    if settings is None:
        return (root / STATE / "complete" / seq).is_file()
    return completion_problem(root, seq, settings) is None


def run_sequence(root: Path, index: int, settings: SimulationSettings,
                 progress: Callable[[int], None] | None = None) -> str:
    """Simulate one sequence into ``root`` atomically (see module doc); returns its id."""
    seq = sequence_name(index)
    if is_complete(root, seq, settings):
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
        record = {"attempt": attempt, "files": _manifest(root, seq, settings)}
        _write_text(root / STATE / "complete" / seq, json_text(record, indent=1) + "\n")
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
    from flowmot.detector import detector_name

    cfg = json_text(settings.as_dict(), indent=2, sort_keys=True)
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
  detection/{detector_name(settings.detector)}_<Category>_<split>/SSSS.txt  simulated detections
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
    with _root_lock(root):
        todo = []
        for i in range(settings.sequences):
            problem = completion_problem(root, sequence_name(i), settings)
            if problem is not None and problem != "not complete":
                warnings.warn(f"sequence {sequence_name(i)} was marked complete but {problem}; "
                              "simulating it again", FlowMOTWarning, stacklevel=2)
                (root / STATE / "complete" / sequence_name(i)).unlink()
            if problem is not None:
                todo.append(i)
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


@contextlib.contextmanager
def _root_lock(root: Path):
    """Hold ``<root>/.flowmot/lock`` (``flock``) for the run: a second run on the same root
    stops with an error instead of mixing its writes with the first's."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    (root / STATE).mkdir(parents=True, exist_ok=True)
    with open(root / STATE / "lock", "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError("another `flowmot simulate` is writing into this root; wait for "
                             "it to finish (or stop it) and run again", root) from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _worker(root: str, index: int, settings: SimulationSettings) -> str:
    """One sequence, in a pool or Ray worker (a module-level function, so it pickles)."""
    return run_sequence(Path(root), index, settings, lambda frames: None)


def _check_settings(settings: SimulationSettings, workers: int) -> None:
    from envs.lidar_env import lidar_spec_from_config
    from envs.scenarios import env_names, make_config
    from flowmot.detector import detector_model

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
    detector_model(settings.detector)  # an unknown preset or a bad model file fails here
    config = make_config(settings.env, settings.env_overrides())  # checks hz, speed, ...
    lidar_spec_from_config(config)
