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
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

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
    if make_parents:
        target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            if fsync:
                os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o666 & ~_UMASK)
        os.replace(tmp_name, target)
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
