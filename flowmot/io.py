"""Atomic file writes: write to a temporary file beside the target, then rename.

A reader (or a crash) never sees a half-written file: either the old content
or the complete new content is at ``path``. The temporary file lives in the
same folder as the target so that :func:`os.replace` is an atomic rename on
POSIX and Windows. On any exception inside the ``with`` block the temporary
file is removed and the target is left untouched.

Used by every writer in :mod:`flowmot.kitti` and meant for reuse across the
project (datasets export, checkpoints, JSON results)::

    from flowmot.io import atomic_open, atomic_write_text

    atomic_write_text("out/summary.json", json.dumps(result))
    with atomic_open("out/cloud.bin", "wb") as handle:
        points.astype("<f4").tofile(handle)
    with atomic_open("out/model.pt", "wb") as handle:
        torch.save(state, handle)

Output places are checked before work starts (:func:`ensure_output_dir`,
:func:`check_output_file`) and an ``OSError`` of a write (full disk, read-only
file system, no permission) becomes an :class:`~flowmot.errors.InputError`
naming the path and the reason, so the CLI prints one line and exits 2.
JSON is written strictly (:func:`json_text`: NaN and infinities become
``null``), never as the bare ``NaN`` Python's ``json`` module emits by default.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from flowmot.errors import InputError

# Files created by mkstemp are 0600; give the final file the permissions a
# plain open() would (0666 minus the process umask). Read once at import:
# os.umask can only be read by setting it, which is not thread-safe later.
_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "w",
    *,
    make_parents: bool = True,
    fsync: bool = False,
    **open_kwargs: Any,
) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` when the block exits cleanly.

    Args:
        path: the final file.
        mode: ``"w"`` (text) or ``"wb"`` (binary); ``"x"`` variants are refused.
        make_parents: create missing parent folders.
        fsync: flush to disk before renaming (survives power loss; slower, so
            off by default: the rename alone already protects against crashes
            of this process).
        **open_kwargs: passed to :func:`open` (e.g. ``encoding``, ``newline``).

    Yields:
        The open temporary file.
    """
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_open supports modes 'w', 'wt' and 'wb', not {mode!r}")
    if "b" not in mode:
        open_kwargs.setdefault("encoding", "utf-8")
    target = Path(path)
    try:
        if make_parents:
            target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                        dir=target.parent)
    except OSError as error:
        raise output_error(error, target) from None
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            try:
                yield handle
            except OSError as error:
                # only the disk-full family is surely about our write (the block may
                # also read other files, whose errors must keep their own meaning)
                if error.errno in _DISK_FULL:
                    raise output_error(error, target) from None
                raise
            handle.flush()
            if fsync:
                os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o666 & ~_UMASK)
        os.replace(tmp_name, target)
    except OSError as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise output_error(error, target) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_text(
    path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8", fsync: bool = False
) -> None:
    """Write ``text`` to ``path`` atomically (parents created, ``\\n`` line ends kept)."""
    with atomic_open(path, "w", encoding=encoding, newline="", fsync=fsync) as handle:
        handle.write(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, fsync: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (parents created)."""
    with atomic_open(path, "wb", fsync=fsync) as handle:
        handle.write(data)


# --- output places -----------------------------------------------------------------------

_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
_REASONS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large for the file system",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied (not writable)",
    errno.EPERM: "permission denied (not writable)",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "is a folder, not a file",
    errno.EEXIST: "already exists",
}


def output_error(error: OSError, path: str | os.PathLike[str], flag: str | None = None
                 ) -> InputError:
    """An :class:`InputError` for a failed write: the path, the flag if given, the reason."""
    reason = _REASONS.get(error.errno or -1, error.strerror or str(error))
    prefix = f"{flag}: " if flag else ""
    return InputError(f"{prefix}cannot write: {reason}", path)


def _probe_writable(folder: Path, flag: str | None, target: Path) -> None:
    """Create and remove a file in ``folder`` (where ``target`` would be made): the only
    honest writability test (root ignores mode bits, a read-only mount refuses everyone)."""
    where = "" if folder == target else f" (in {folder})"
    try:
        fd, name = tempfile.mkstemp(prefix=".flowmot-probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as error:
        reason = _REASONS.get(error.errno or -1, error.strerror or str(error))
        raise InputError(f"{flag + ': ' if flag else ''}cannot write{where}: {reason}",
                         target) from None
    with contextlib.suppress(OSError):
        if os.statvfs(folder).f_bavail == 0:
            raise InputError(f"{flag + ': ' if flag else ''}cannot write{where}: no space left "
                             "on the device", target)


def _nearest_existing(path: Path, flag: str | None) -> Path:
    """The closest existing ancestor of ``path``; it must be a folder."""
    ancestor = path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{flag + ': ' if flag else ''}cannot write: {ancestor} is a file, "
                         "not a folder", path)
    return ancestor


def check_output_dir(path: str | os.PathLike[str], flag: str | None = None) -> None:
    """Check that ``path`` is, or can be created as, a writable folder (nothing is created).

    Raises:
        InputError: ``path`` (or a parent) is a file, or the place is read-only,
            not permitted or full; the message names the path and the reason.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{flag + ': ' if flag else ''}exists and is a file, not a folder",
                         folder)
    _probe_writable(_nearest_existing(folder, flag), flag, folder)


def check_output_file(path: str | os.PathLike[str], flag: str | None = None) -> None:
    """Check that the file ``path`` can be written (its folder writable or creatable).

    Raises:
        InputError: ``path`` is a folder, a parent is a file, or the place is
            read-only, not permitted or full.
    """
    target = Path(path)
    if target.is_dir():
        raise InputError(f"{flag + ': ' if flag else ''}is a folder, not a file", target)
    if target.parent.exists() and not target.parent.is_dir():
        raise InputError(f"{flag + ': ' if flag else ''}cannot write: {target.parent} is a "
                         "file, not a folder", target)
    _probe_writable(_nearest_existing(target.parent, flag), flag, target)


def make_output_dir(path: str | os.PathLike[str], flag: str | None = None) -> list[Path]:
    """Check (:func:`check_output_dir`) and create the folder ``path``.

    Returns:
        The folders this call created, deepest first, for :func:`remove_empty_dirs`
        when the run then fails.
    """
    folder = Path(path)
    check_output_dir(folder, flag)
    created = []
    probe = folder
    while not probe.exists():
        created.append(probe)
        probe = probe.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise output_error(error, folder, flag) from None
    return created


def remove_empty_dirs(folders: list[Path]) -> None:
    """Remove each folder that is empty, in order (deepest first); others are kept."""
    for folder in folders:
        with contextlib.suppress(OSError):
            folder.rmdir()


@contextlib.contextmanager
def output_dir(path: str | os.PathLike[str], flag: str | None = None) -> Iterator[Path]:
    """Check and create the output folder ``path``; if the block fails, remove the
    folders this created that are still empty (a failed run leaves no empty ``--out``)."""
    created = make_output_dir(path, flag)
    try:
        yield Path(path)
    except BaseException:
        remove_empty_dirs(created)
        raise


# --- strict JSON -------------------------------------------------------------------------

def _strict(value: Any) -> Any:
    """``value`` with NaN/inf floats as None and numpy scalars/arrays as Python values."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, str):  # numpy scalar or array
        return _strict(value.tolist())
    return value


def json_text(value: Any, **dumps_kwargs: Any) -> str:
    """Strict JSON of ``value`` (NaN and infinities as ``null``; ``allow_nan=False``)."""
    return json.dumps(_strict(value), allow_nan=False, **dumps_kwargs)


def atomic_write_json(path: str | os.PathLike[str], value: Any, *, indent: int | None = 2
                      ) -> None:
    """Write ``value`` as strict JSON (newline-terminated) to ``path``, atomically."""
    atomic_write_text(path, json_text(value, indent=indent) + "\n")
