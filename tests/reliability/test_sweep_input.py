"""`flowmot sweep` resumes safely: damaged cell files are run again (named in a warning),
cells made with other simulation settings are refused, stale temporary files of a killed
run are removed, an interrupted sweep whose cells are all done still writes its table, and
Ray addresses are checked before anything waits on them."""

from __future__ import annotations

import json
import re
import time

import pytest

from flowmot.errors import FlowMOTWarning, InputError
from flowmot.experiments.sweep import make_cells, run_sweep
from tests.reliability.conftest import assert_one_line_error, run_cli

SIM_FLAGS = {"sequences": 1, "frames": 8, "lidar": "vlp16", "hz": 10}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished one-cell sweep (AB3DMOT on one 8-frame VLP-16 sequence)."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    cells = make_cells(["highway"], [1.0], 1, [10], ["none"], ["ab3dmot"], ["nn"])
    rows = run_sweep(out, cells, SIM_FLAGS)
    return out, cells, rows


def _cell_file(out, cells):
    return out / "cells" / f"{cells[0].key}.json"


@pytest.mark.parametrize("damage", ["truncated", "empty object"])
def test_a_damaged_cell_file_is_run_again_and_named(finished, damage, tmp_path):
    out, cells, rows = finished
    path = _cell_file(out, cells)
    good = path.read_text()
    path.write_text(good[: len(good) // 2] if damage == "truncated" else "{}")
    try:
        with pytest.warns(FlowMOTWarning, match=str(path)):
            again = run_sweep(out, cells, SIM_FLAGS)
        assert again == rows
        assert json.loads(path.read_text())["simulation"] == SIM_FLAGS
    finally:
        path.write_text(good)


@pytest.mark.parametrize("other, named", [
    ({"frames": 20}, "--frames 8 (asked 20)"),
    ({"sequences": 2}, "--sequences 1 (asked 2)"),
    ({"lidar": "hdl64e"}, "--lidar 'vlp16' (asked 'hdl64e')"),
])
def test_cells_of_other_simulation_settings_are_refused(finished, other, named):
    out, cells, _ = finished
    before = _cell_file(out, cells).read_bytes()
    with pytest.raises(InputError, match=re.escape(named)) as caught:
        run_sweep(out, cells, {**SIM_FLAGS, **other})
    assert str(_cell_file(out, cells)) in str(caught.value)
    assert _cell_file(out, cells).read_bytes() == before


def test_stale_temporaries_of_a_killed_run_are_removed(finished):
    out, cells, rows = finished
    stale = [out / ".curves_3d.png.abc123.tmp",
             out / "results" / cells[0].key / "eval" / ".curves_3d_iou0.25.png.x1.tmp",
             out / "cells" / f".{cells[0].key}.json.q9.tmp"]
    for path in stale:
        path.write_bytes(b"half a png")
    assert run_sweep(out, cells, SIM_FLAGS) == rows
    assert [p for p in stale if p.exists()] == []


def test_an_interrupt_after_every_cell_still_writes_the_table(finished, monkeypatch):
    out, cells, rows = finished
    (out / "sweep.csv").unlink()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("flowmot.experiments.sweep.run_tasks", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(out, cells, SIM_FLAGS)
    assert (out / "sweep.csv").is_file()
    assert len((out / "sweep.csv").read_text().splitlines()) == 1 + len(rows)


@pytest.mark.parametrize("address, named", [
    ("not an address", "HOST:PORT"),
    ("ray://127.0.0.1:10001", "ray[client]"),
])
def test_a_malformed_or_unsupported_address_is_refused(address, named, capsys, tmp_path):
    code, _, err = run_cli(capsys, "sweep", "--out", tmp_path / "out", "--backend", "ray",
                           "--address", address, "--tracker", "ab3dmot")
    assert_one_line_error(code, err, "--address", named)
    assert not (tmp_path / "out").exists()


def test_an_address_where_nothing_listens_fails_fast(capsys, tmp_path):
    start = time.monotonic()
    code, _, err = run_cli(capsys, "sweep", "--out", tmp_path / "out", "--backend", "ray",
                           "--address", "127.0.0.1:1", "--tracker", "ab3dmot")
    assert time.monotonic() - start < 30
    assert_one_line_error(code, err, "--address 127.0.0.1:1")
