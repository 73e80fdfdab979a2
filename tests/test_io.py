"""Atomic writes: complete files or nothing, no temporary files left behind."""

from __future__ import annotations

import os
import stat

import pytest

from flowmot.io import atomic_open, atomic_write_bytes, atomic_write_text


def test_text_and_bytes(tmp_path):
    target = tmp_path / "a" / "b" / "out.txt"
    atomic_write_text(target, "line 1\nline 2\n")
    assert target.read_bytes() == b"line 1\nline 2\n"
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert os.listdir(target.parent) == ["out.txt"]


def test_failure_keeps_old_content_and_cleans_up(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as handle:
        handle.write("half of the new")
        raise RuntimeError("crash in the middle")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_no_file_until_complete(tmp_path):
    target = tmp_path / "out.bin"
    with atomic_open(target, "wb", fsync=True) as handle:
        handle.write(b"abc")
        assert not target.exists()
    assert target.read_bytes() == b"abc"


def test_permissions_like_plain_open(tmp_path):
    atomic_write_text(tmp_path / "atomic.txt", "x")
    (tmp_path / "plain.txt").write_text("x")
    mode = stat.S_IMODE
    assert mode(os.stat(tmp_path / "atomic.txt").st_mode) == mode(
        os.stat(tmp_path / "plain.txt").st_mode
    )


def test_refuses_append_mode(tmp_path):
    with pytest.raises(ValueError, match="modes"), atomic_open(tmp_path / "x", "a"):
        pass
