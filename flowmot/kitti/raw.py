"""KITTI *raw* drives: ``<drive>/velodyne_points/data/NNNNNNNNNN.bin`` (+ calib, oxts).

A raw drive folder (``2011_09_26_drive_0001_sync/`` as downloaded, or a sample of one)
holds one ``.bin`` scan per frame under ``velodyne_points/data/``, named by the drive's own
10-digit frame number (a sample may start anywhere, e.g. ``0000000018.bin``); GPS/IMU
records one file per frame under ``oxts/data/`` when present; and calibration files either
next to the drive or in its parent (the date folder): ``calib_*.txt`` (raw layout) or a
``calib.txt`` in the tracking layout (the shared sample's).

    >>> drive = RawDrive("../shared/data/kitti-raw-2011_09_26-sample")  # doctest: +SKIP
    >>> len(drive), drive.frame_ids[:2], drive.points(0).shape           # doctest: +SKIP
    (40, [18, 19], (111845, 4))
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowmot.errors import InputError
from flowmot.kitti._text import PathLike
from flowmot.kitti.velodyne import read_velodyne

SCAN_FOLDER = Path("velodyne_points") / "data"
OXTS_FOLDER = Path("oxts") / "data"


def is_raw_drive(path: PathLike) -> bool:
    """Whether ``path`` is a folder with KITTI raw's ``velodyne_points/data/*.bin``."""
    folder = Path(path) / SCAN_FOLDER
    return folder.is_dir() and any(folder.glob("*.bin"))


class RawDrive:
    """One KITTI raw drive (or a sample of one): scans by index, frame ids, calib, oxts.

    Args:
        path: the drive folder (the one holding ``velodyne_points/``).

    Raises:
        InputError: no ``velodyne_points/data/*.bin`` in ``path``, or a scan file whose
            name is not a frame number.
    """

    def __init__(self, path: PathLike):
        self.path = Path(path)
        folder = self.path / SCAN_FOLDER
        if not folder.is_dir():
            raise InputError(f"not a KITTI raw drive: no {SCAN_FOLDER}/ folder", self.path)
        files = sorted(folder.glob("*.bin"))
        if not files:
            raise InputError("no .bin scans", folder)
        ids = []
        for f in files:
            if not f.stem.isdigit():
                raise InputError("scan name is not a frame number (NNNNNNNNNN.bin)", f)
            ids.append(int(f.stem))
        order = np.argsort(ids, kind="stable")
        self._files = [files[i] for i in order]
        self.frame_ids: list[int] = [ids[i] for i in order]

    def __len__(self) -> int:
        return len(self._files)

    def __repr__(self) -> str:
        return f"RawDrive({str(self.path)!r}, {len(self)} scans)"

    def scan_path(self, i: int) -> Path:
        """Path of the ``i``-th scan (in frame order)."""
        return self._files[i]

    def points(self, i: int) -> np.ndarray:
        """The ``i``-th scan as ``(N, 4)`` float32 x, y, z, reflectance (LiDAR frame)."""
        return read_velodyne(self._files[i])

    def consecutive_pairs(self) -> list[tuple[int, int]]:
        """Index pairs ``(i, i + 1)`` whose frame ids are consecutive (no gap)."""
        return [(i, i + 1) for i in range(len(self) - 1)
                if self.frame_ids[i + 1] == self.frame_ids[i] + 1]

    def calib_files(self) -> dict[str, Path]:
        """Calibration files found next to the drive or in its parent, by file stem."""
        out: dict[str, Path] = {}
        for folder in (self.path.parent, self.path):  # the drive's own win
            for f in sorted(folder.glob("calib*.txt")):
                out[f.stem] = f
        return out

    def calib(self):
        """:class:`flowmot.kitti.calib.Calib` from a tracking-layout ``calib.txt``, else None.

        (Raw's ``calib_velo_to_cam.txt``/``calib_cam_to_cam.txt`` pair is listed by
        :meth:`calib_files` but not converted here.)
        """
        path = self.calib_files().get("calib")
        if path is None:
            return None
        from flowmot.kitti.calib import read_calib
        return read_calib(path)

    def oxts(self) -> np.ndarray | None:
        """``(N, 30)`` GPS/IMU records of every scan's frame, or None without ``oxts/data``.

        Raises:
            InputError: a scan's frame has no oxts file.
        """
        folder = self.path / OXTS_FOLDER
        if not folder.is_dir():
            return None
        from flowmot.kitti.oxts import read_oxts
        rows = []
        for fid in self.frame_ids:
            f = folder / f"{fid:010d}.txt"
            if not f.is_file():
                raise InputError(f"no oxts record for frame {fid}", f)
            rows.append(read_oxts(f).reshape(-1))
        return np.stack(rows)
