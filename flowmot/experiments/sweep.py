"""The robustness sweep: trackers against frame rate, traffic speed, frame drops and scene.

A *cell* is one (env, speed scale, seed, frame rate, drop pattern, tracker,
flow estimator) combination. Cells sharing (env, speed scale, seed) share one
simulated root, simulated once. Every finished cell is written as
``cells/<key>.json`` with the simulation settings it was made with (sequences,
frames, LiDAR, base rate); a re-run skips those, so an interrupted sweep resumes
where it stopped. A cell file made with other settings is refused (one line naming
the file and each setting); one that does not parse or lacks the cell's fields is
run again, with a warning naming it. A resumed sweep first removes the hidden
temporary files (``.NAME.*.tmp``) that a killed run left in its output, and a sweep
interrupted once every cell is done still writes ``sweep.csv``/``sweep.json``.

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
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from flowmot.backends import Backend, run_tasks
from flowmot.errors import FlowMOTWarning, InputError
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
    """The grid. A tracker without ``uses_flow`` (AB3DMOT) gets one cell per setting (flow
    ``-``); an unknown tracker or estimator name is an InputError listing the valid ones.

    ``seeds`` is a count (seeds ``0 .. seeds-1``) or the seeds themselves.
    """
    from flowmot.track import TRACKERS

    for drop in drops:
        dropped_frames(drop, 10)  # validates the name
    uses_flow = {tracker: TRACKERS.entry(tracker).uses_flow for tracker in trackers}
    if any(uses_flow.values()):
        from flowmot.flow.estimators import tracking_flows

        valid = tracking_flows()
        for flow in flows:
            if flow not in valid:
                raise InputError(f"--flow {flow!r}: choose from {', '.join(valid)}")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    cells = []
    for env, speed, seed, hz, drop in itertools.product(
        envs, speed_scales, seed_list, hzs, drops
    ):
        for tracker in trackers:
            for flow in flows if uses_flow[tracker] else ["-"]:
                cells.append(Cell(env, float(speed), seed, float(hz), drop, tracker, flow))
    return cells


def finished_row(path: Path, cell: Cell, sim_flags: dict) -> dict | None:
    """The row of a finished cell file, or None if the cell must run (missing or damaged).

    Raises:
        InputError: the file was made with other simulation settings (``sim_flags``).
    """
    if not path.exists():
        return None
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        saved, why = None, f"unreadable ({error})"
    else:
        why = "not a finished cell"
    expected = asdict(cell)
    if (isinstance(saved, dict) and all(k in saved for k in METRIC_KEYS)
            and all(saved.get(k) == v for k, v in expected.items())):
        made_with = saved.pop("simulation", None)
        if made_with != sim_flags:
            raise InputError(_settings_mismatch(made_with, sim_flags), path)
        return saved
    warnings.warn(f"{path}: {why}; running the cell again", FlowMOTWarning, stacklevel=2)
    return None


def _settings_mismatch(made_with: dict | None, asked: dict) -> str:
    if not isinstance(made_with, dict):
        return ("made without recorded simulation settings; use another --out or remove "
                "the cells/ folder")
    flags = {"sequences": "--sequences", "frames": "--frames", "lidar": "--lidar", "hz": "hz"}
    differ = [f"{flags.get(k, k)} {made_with.get(k)!r} (asked {asked.get(k)!r})"
              for k in sorted(set(made_with) | set(asked)) if made_with.get(k) != asked.get(k)]
    return f"made with {', '.join(differ)}; use another --out or the same settings"


def run_group(out: Path, cells: Sequence[Cell], sim_flags: dict) -> list[dict]:
    """Simulate the root shared by ``cells`` (if needed) and run every unfinished cell."""
    first = cells[0]
    root = out / "data" / first.data_key
    done = {cell.key: finished_row(out / "cells" / f"{cell.key}.json", cell, sim_flags)
            for cell in cells}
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
        if done[cell.key] is not None:
            rows.append(done[cell.key])
            continue
        metrics = track_and_evaluate(
            root,
            out / "results" / cell.key,
            tracker=cell.tracker,
            flow="zero" if cell.flow == "-" else cell.flow,
            hz=cell.hz,
            split="all",
            drop_frames=dropped_frames(cell.drop, int(sim_flags.get("frames", 100))),
        )
        row = {**asdict(cell), **{k: metrics.get(k) for k in METRIC_KEYS}}
        atomic_write_text(out / "cells" / f"{cell.key}.json",
                          json_text({**row, "simulation": sim_flags}, indent=1))
        rows.append(row)
    return rows


def remove_stale_temporaries(out: Path) -> int:
    """Delete the hidden ``.NAME.*.tmp`` files of :func:`flowmot.io.atomic_open` that a
    killed run left under ``out`` (outside the simulated roots, which clean their own);
    returns how many. Only safe while no other run writes into ``out``."""
    removed = 0
    for path in out.rglob(".*.tmp") if out.is_dir() else []:
        if path.is_file() and "data" not in path.relative_to(out).parts[:1]:
            path.unlink(missing_ok=True)
            removed += 1
    return removed


def run_sweep(out: Path, cells: Sequence[Cell], sim_flags: dict, workers: int = 1,
              backend: Backend | None = None) -> list[dict]:
    """Run every cell (resuming finished ones) and write ``sweep.csv`` / ``sweep.json``.

    ``backend`` (default: a local pool of ``workers`` processes) runs one task per
    simulated root; rows come back in grid order whatever the backend. Interrupted
    (Ctrl-C) after every cell finished, the tables are still written.
    """
    backend = backend or Backend("local", workers)
    groups: dict[str, list[Cell]] = {}
    for cell in cells:
        groups.setdefault(cell.data_key, []).append(cell)
    group_list = list(groups.values())
    for cell in cells:  # refuse cells of other settings, drop damaged ones, before any work
        path = out / "cells" / f"{cell.key}.json"
        if finished_row(path, cell, sim_flags) is None:
            path.unlink(missing_ok=True)
    remove_stale_temporaries(out)
    try:
        with tqdm(total=len(cells), desc="sweep cells", unit="cell") as progress:
            results = run_tasks(
                run_group, [(out, g, sim_flags) for g in group_list], backend,
                on_done=lambda index, rows: progress.update(len(group_list[index])))
    except KeyboardInterrupt:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FlowMOTWarning)
            rows = [finished_row(out / "cells" / f"{c.key}.json", c, sim_flags) for c in cells]
        if all(row is not None for row in rows):
            write_table(out, rows)
        raise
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


def format_sweep_table(rows: list[dict]) -> str:
    """A people table: mean over seeds, percentages for rates."""
    from collections import defaultdict

    import numpy as np

    from flowmot.experiments.plots import method_name

    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        key = (row["env"], row["speed_scale"], row["hz"], row["drop"], method_name(row))
        groups[key].append(row)
    header = (
        f"{'env':<12} {'speed':>5} {'Hz':>5} {'drop':<10} {'method':<20} "
        f"{'sAMOTA':>7} {'MOTA':>7} {'IDS':>6} {'FRAG':>6} seeds"
    )
    lines = [header, "-" * len(header)]

    def mean(group: list[dict], metric: str) -> float:
        values = [r[metric] for r in group if r.get(metric) is not None]
        return float(np.mean(values)) if values else float("nan")

    for key in sorted(groups):
        g = groups[key]

        lines.append(
            f"{key[0]:<12} {key[1]:>5g} {key[2]:>5g} {key[3]:<10} {key[4]:<20} "
            f"{100 * mean(g, 'sAMOTA'):7.2f} {100 * mean(g, 'MOTA'):7.2f} "
            f"{mean(g, 'IDS'):6.1f} {mean(g, 'FRAG'):6.1f} {len(g)}"
        )
    return "\n".join(lines)
