"""The robustness sweep: trackers against frame rate, traffic speed, frame drops and scene.

A *cell* is one (env, speed scale, seed, frame rate, drop pattern, tracker,
flow estimator) combination. Cells sharing (env, speed scale, seed) share one
simulated root, simulated once. Every finished cell is written as
``cells/<key>.json``; a re-run skips those, so an interrupted sweep resumes
where it stopped.

The unit of work is :func:`run_group` (one simulated root and its cells), a function of
its arguments that writes only under ``out`` and skips what is finished there. The groups
run on a :class:`flowmot.backends.Backend`: this process, a local process pool
(``--workers N``) or Ray tasks (``--backend ray [--address ADDR]``, several machines over
a shared filesystem; docs/distributed.md). Results are collected in grid order, so
``sweep.csv``/``sweep.json`` have the same bytes whatever the backend.
"""

from __future__ import annotations

import csv
import itertools
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from flowmot.backends import Backend, run_tasks
from flowmot.errors import InputError
from flowmot.experiments.steps import METRIC_KEYS, simulate, track_and_evaluate
from flowmot.io import atomic_write_text, json_text

#: Named frame-drop patterns (frame ids removed from every sequence before tracking).
#: ``kitti0001`` mimics KITTI sequence 0001, whose frames 177-180 are missing —
#: scaled to short synthetic sequences as 4 consecutive frames from a third in.
DROP_PATTERNS = ("none", "kitti0001", "every7")


@dataclass(frozen=True)
class Cell:
    """One configuration of the sweep."""

    env: str
    speed_scale: float
    seed: int
    hz: float
    drop: str
    tracker: str
    flow: str

    @property
    def key(self) -> str:
        return (
            f"{self.env}_x{self.speed_scale:g}_s{self.seed}_{self.hz:g}hz_{self.drop}_"
            f"{self.tracker}_{self.flow}"
        )

    @property
    def data_key(self) -> str:
        return f"{self.env}_x{self.speed_scale:g}_s{self.seed}"


def dropped_frames(pattern: str, n_frames: int) -> list[int]:
    """Frame ids a drop pattern removes from an ``n_frames``-long sequence."""
    if pattern == "none":
        return []
    if pattern == "kitti0001":
        start = n_frames // 3
        return list(range(start, min(start + 4, n_frames)))
    if pattern == "every7":
        return list(range(6, n_frames, 7))
    raise InputError(f"unknown drop pattern {pattern!r}; choose from {', '.join(DROP_PATTERNS)}")


def make_cells(
    envs: Sequence[str],
    speed_scales: Sequence[float],
    seeds: int | Sequence[int],
    hzs: Sequence[float],
    drops: Sequence[str],
    trackers: Sequence[str],
    flows: Sequence[str],
) -> list[Cell]:
    """The grid. AB3DMOT uses no flow, so it gets one cell per setting (flow ``-``).

    ``seeds`` is a count (seeds ``0 .. seeds-1``) or the seeds themselves.
    """
    for drop in drops:
        dropped_frames(drop, 10)  # validates the name
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    cells = []
    for env, speed, seed, hz, drop in itertools.product(
        envs, speed_scales, seed_list, hzs, drops
    ):
        for tracker in trackers:
            for flow in flows if tracker == "flowmot" else ["-"]:
                cells.append(Cell(env, float(speed), seed, float(hz), drop, tracker, flow))
    return cells


def run_group(out: Path, cells: Sequence[Cell], sim_flags: dict) -> list[dict]:
    """Simulate the root shared by ``cells`` (if needed) and run every unfinished cell."""
    first = cells[0]
    root = out / "data" / first.data_key
    simulate(
        root,
        env=first.env,
        speed_scale=first.speed_scale,
        seed=first.seed,
        val_fraction=1.0,
        **sim_flags,
    )
    rows = []
    for cell in cells:
        cell_path = out / "cells" / f"{cell.key}.json"
        if cell_path.exists():
            rows.append(json.loads(cell_path.read_text()))
            continue
        extra = []
        drop = dropped_frames(cell.drop, int(sim_flags.get("frames", 100)))
        if drop:
            extra = ["--drop-frames", ",".join(map(str, drop))]
        metrics = track_and_evaluate(
            root,
            out / "results" / cell.key,
            tracker=cell.tracker,
            flow="zero" if cell.flow == "-" else cell.flow,
            hz=cell.hz,
            split="all",
            extra_track_args=extra,
        )
        row = {**asdict(cell), **{k: metrics.get(k) for k in METRIC_KEYS}}
        atomic_write_text(cell_path, json_text(row, indent=1))
        rows.append(row)
    return rows


def run_sweep(out: Path, cells: Sequence[Cell], sim_flags: dict, workers: int = 1,
              backend: Backend | None = None) -> list[dict]:
    """Run every cell (resuming finished ones) and write ``sweep.csv`` / ``sweep.json``.

    ``backend`` (default: a local pool of ``workers`` processes) runs one task per
    simulated root; rows come back in grid order whatever the backend.
    """
    backend = backend or Backend("local", workers)
    groups: dict[str, list[Cell]] = {}
    for cell in cells:
        groups.setdefault(cell.data_key, []).append(cell)
    group_list = list(groups.values())
    with tqdm(total=len(cells), desc="sweep cells", unit="cell") as progress:
        results = run_tasks(run_group, [(out, g, sim_flags) for g in group_list], backend,
                            on_done=lambda index, rows: progress.update(len(group_list[index])))
    rows = [row for group_rows in results for row in group_rows]
    write_table(out, rows)
    return rows


def write_table(out: Path, rows: Sequence[dict]) -> None:
    """Tidy CSV and JSON of every cell."""
    if not rows:
        return
    fields = list(rows[0].keys())
    lines = [",".join(fields)]
    for row in rows:
        lines.append(",".join(_csv_value(row[f]) for f in fields))
    atomic_write_text(out / "sweep.csv", "\n".join(lines) + "\n")
    seeds = sorted({int(row["seed"]) for row in rows})
    atomic_write_text(out / "sweep.json",
                      json_text({"seeds": seeds, "cells": list(rows)}, indent=1))


def _csv_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "" if value is None else str(value)


def read_table(path: Path) -> list[dict]:
    """Read ``sweep.csv`` back (numbers as floats)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key, value in row.items():
            try:
                row[key] = float(value)
            except (TypeError, ValueError):
                pass
    return rows
