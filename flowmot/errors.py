"""Exceptions that the CLI turns into one line on stderr and exit status 2."""

from __future__ import annotations

from pathlib import Path


class FlowMOTError(Exception):
    """Base class for errors caused by bad input (not by bugs)."""


class InputError(FlowMOTError):
    """Bad user input: a missing file, an unknown name, an unusable value.

    Args:
        message: what is wrong.
        path: the file at fault, if any.
        line: the 1-based line number at fault, if any.
    """

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path if line is None else f"{self.path}:{line}"
            where += ": "
        super().__init__(where + message)


class KittiFormatError(InputError):
    """A KITTI-format file (calib, label, result, detection, .bin, oxts) is malformed."""


class FlowMOTWarning(UserWarning):
    """Degraded but usable input or output (a read-only cache, fallback predictions).

    The CLI prints these as one ``flowmot CMD: warning: ...`` line each.
    """
