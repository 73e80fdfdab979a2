"""The Ray backend: same results as the local pool, retried workers, a local Ray cluster."""

from __future__ import annotations

import filecmp
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from flowmot.backends import Backend, run_tasks
from flowmot.experiments.sweep import make_cells, run_group, run_sweep

ray = pytest.importorskip("ray")

#: A tiny grid: one VLP-16 root of 1 x 8 frames, two rates, FlowMOT (nn) and AB3DMOT.
SIM_FLAGS = {"sequences": 1, "frames": 8, "lidar": "vlp16", "hz": 10}


def tiny_cells(seeds=(0,)):
    return make_cells(["highway"], [1.0], seeds, [10, 5], ["none"], ["flowmot", "ab3dmot"],
                      ["nn"])


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` but the flow cache and run.json (which records timings)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and "cache" not in p.parts and p.name != "run.json"}


def test_the_task_function_runs_and_resumes(tmp_path):
    cells = tiny_cells()
    rows = run_group(tmp_path, cells, SIM_FLAGS)
    assert [r["tracker"] for r in rows] == [c.tracker for c in cells]
    assert all(0.0 <= r["sAMOTA"] <= 1.0 for r in rows)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*.json")}
    assert run_group(tmp_path, cells, SIM_FLAGS) == rows
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps  # nothing recomputed


def test_ray_tasks_give_the_local_results_in_order():
    tasks = [(i, i + 1) for i in range(6)]
    import operator

    seen = []
    out = run_tasks(operator.mul, tasks, Backend("ray", 2), on_done=lambda i, r: seen.append(i))
    assert out == [a * b for a, b in tasks]
    assert sorted(seen) == list(range(6))
    assert not ray.is_initialized()  # a Ray started here is shut down again


@pytest.mark.slow
def test_sweep_is_byte_identical_on_ray_and_the_local_pool(tmp_path):
    cells = tiny_cells(seeds=(0, 1))
    out = tmp_path / "sweep"  # the same path for both runs: summaries name it
    run_sweep(out, cells, SIM_FLAGS, backend=Backend("local", 2))
    local = _tree(out)
    shutil.rmtree(out)
    run_sweep(out, cells, SIM_FLAGS, backend=Backend("ray", 2))
    on_ray = _tree(out)
    assert local.keys() == on_ray.keys()
    assert [k for k in local if local[k] != on_ray[k]] == []


def _killed_once(marker: str, delay: float, *task):
    """Run ``run_group(*task)``, but the first attempt's worker is SIGKILLed mid-work."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        threading.Timer(delay, os.kill, (os.getpid(), signal.SIGKILL)).start()
    return run_group(*task)


@pytest.mark.slow
def test_a_killed_ray_worker_is_retried_and_the_results_are_unchanged(tmp_path):
    cells = tiny_cells()
    reference = run_sweep(tmp_path / "ref", cells, SIM_FLAGS)
    out = tmp_path / "killed"
    marker = str(tmp_path / "killed-once")
    rows = run_tasks(_killed_once, [(marker, 4.0, out, cells, SIM_FLAGS)], Backend("ray", 1))[0]
    assert os.path.exists(marker)  # the first attempt did start (and was killed)
    assert rows == reference
    ref_cells, got_cells = tmp_path / "ref" / "cells", out / "cells"
    assert filecmp.cmpfiles(ref_cells, got_cells, sorted(os.listdir(ref_cells)),
                            shallow=False)[0] == sorted(os.listdir(ref_cells))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("ray") is None, reason="the ray CLI is not on PATH")
def test_recipe_local_multi_process_cluster(tmp_path):
    """docs/distributed.md's recipe: `ray start --head`, a second node, `sweep --address`."""
    port = "6391"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    start = ["ray", "start", "--num-cpus", "1", "--disable-usage-stats"]
    try:
        subprocess.run([*start, "--head", "--port", port, "--include-dashboard", "false"],
                       check=True, capture_output=True, env=env, timeout=120)
        subprocess.run([*start, "--address", f"127.0.0.1:{port}"], check=True,
                       capture_output=True, env=env, timeout=120)
        cmd = [sys.executable, "-m", "flowmot", "sweep", "--out", str(tmp_path / "sweep"),
               "--hz", "10", "5", "--speed-scale", "1.0", "--seeds", "2", "--tracker",
               "ab3dmot", "--sequences", "1", "--frames", "8", "--lidar", "vlp16",
               "--backend", "ray", "--address", f"127.0.0.1:{port}"]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600,
                              cwd=Path(__file__).resolve().parents[2])
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert len(list((tmp_path / "sweep" / "cells").glob("*.json"))) == 4
    finally:
        subprocess.run(["ray", "stop", "--force"], capture_output=True, env=env, timeout=120)
        time.sleep(1)


@pytest.mark.slow
def test_simulate_on_ray_writes_the_same_bytes_as_one_process(tmp_path):
    from flowmot.datasets import SimulationSettings, simulate_dataset
    from tests.datasets.test_export import tree_digest

    settings = SimulationSettings(env="highway", sequences=2, frames=4, lidar="vlp16", seed=11)
    simulate_dataset(tmp_path / "one", settings, command="test", show_progress=False)
    simulate_dataset(tmp_path / "ray", settings, command="test", show_progress=False,
                     backend=Backend("ray", 2))
    assert tree_digest(tmp_path / "ray") == tree_digest(tmp_path / "one")
