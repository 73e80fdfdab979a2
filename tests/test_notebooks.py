"""Execute the walkthrough notebooks on tiny settings, so they never rot.

Each notebook's first code cell is tagged ``parameters``; a cell injected right
after it overrides those values with tiny ones (a VLP-16, a few frames, one
sequence, a temporary output folder), and a cell appended at the end asserts on
what the notebook computed. The kernel is ``python3`` (ipykernel), started in a
temporary folder with the repository on ``PYTHONPATH``.
"""

from __future__ import annotations

import os
from pathlib import Path

import nbclient
import nbformat
import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
CELL_TIMEOUT_S = 300

CHECKS_01 = """
assert len(scan_points) > 1000 and flow.shape == (len(scan_points), 3)
assert np.isfinite(flow).all()
assert moving.sum() > 0 and np.median(gap_flow) < 0.5 * np.median(gap_ego)
assert max(velocity_error) < 0.1, velocity_error
assert frame_rgb.ndim == 3 and frame_rgb.shape[2] == 3 and frame_rgb.std() > 0
assert len(seq) == FRAMES and np.array_equal(pair["pos1"], frame.points[:, :3])
assert pair["flow"].shape == pair["pos1"].shape
assert [s.index for s in live_steps] == list(range(LIVE_FRAMES))
assert live_steps[0].flow is None and live_steps[-1].flow.shape == (len(live_steps[-2].points), 3)
assert len(live_steps[-1].tracklets) > 0 and np.isfinite(live_steps[-1].tracklets.boxes_lidar).all()
"""

CHECKS_02 = """
assert {"flownet3d (shipped)", "flownet3d (brief)", "nn", "zero", "truth"} == set(metrics.index)
assert metrics["EPE3D [m]"].notna().all() and (metrics["pairs"] == EVAL_PAIRS).all()
assert metrics.loc["truth", "EPE3D [m]"] < 1e-6 and metrics.loc["truth", "Acc3DS %"] == 100
assert metrics.loc["zero", "EPE3D [m]"] > 0.1
assert metrics.loc["flownet3d (shipped)", "EPE3D [m]"] < metrics.loc["zero", "EPE3D [m]"]
assert len(history) == EPOCHS and np.isfinite(batch_loss).all()
"""

CHECKS_03 = """
methods = len(FLOWS) + 1  # FlowMOT per flow estimator, plus AB3DMOT
assert len(sweep) == len(HZ) * len(SPEED_SCALES) * SEEDS * methods, len(sweep)
assert sorted(sweep.hz.unique()) == sorted(HZ)
assert sweep["sAMOTA"].between(0, 1).all() and (sweep["IDS"] >= 0).all()
assert plots and all(p.stat().st_size > 1000 for p in plots)
"""

CASES = {
    "01_simulate_and_look.ipynb": (
        {"LIDAR": "vlp16", "STEPS": 2, "FRAMES": 3, "SEQUENCES": 1, "LIVE_FRAMES": 4},
        CHECKS_01,
    ),
    "02_train_and_eval_flownet3d.ipynb": (
        {
            "LIDAR": "vlp16",
            "SEQUENCES": 2,
            "FRAMES": 4,
            "EPOCHS": 1,
            "TRAIN_POINTS": 512,
            "BATCH_SIZE": 2,
            "EVAL_POINTS": 2048,
            "EVAL_PAIRS": 2,
            "THREADS": 2,
        },
        CHECKS_02,
    ),
    "03_speed_sweep.ipynb": (
        {
            "HZ": [10, 5],
            "SPEED_SCALES": [1.0],
            "SEEDS": 1,
            "FLOWS": ["nn", "oracle"],
            "FRAMES": 12,
            "LIDAR": "vlp16",
        },
        CHECKS_03,
    ),
}


def parameters_index(nb) -> int:
    """Position of the cell tagged ``parameters`` (there must be exactly one)."""
    tagged = [i for i, cell in enumerate(nb.cells) if "parameters" in cell.metadata.get("tags", [])]
    assert len(tagged) == 1, f"expected one cell tagged 'parameters', found {len(tagged)}"
    return tagged[0]


def execute(name: str, overrides: dict, checks: str, tmp_path: Path) -> None:
    """Run notebook ``name`` with ``overrides`` injected and ``checks`` appended."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    assignments = {**overrides, "OUT": str(tmp_path / "out")}
    override_src = "\n".join(f"{key} = {value!r}" for key, value in assignments.items())
    at = parameters_index(nb) + 1
    nb.cells.insert(at, nbformat.v4.new_code_cell("# injected by the test\n" + override_src))
    nb.cells.append(nbformat.v4.new_code_cell(checks))
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=CELL_TIMEOUT_S,
        startup_timeout=120,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()


@pytest.fixture
def kernel_env(monkeypatch):
    """The kernel inherits the environment: put the repository first on its path."""
    path = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(REPO), path) if p))
    monkeypatch.setenv("MPLBACKEND", "Agg")


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(CASES)


def test_notebooks_are_saved_executed():
    """The committed notebooks carry outputs (readers see results without running them)."""
    for name in CASES:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        parameters_index(nb)
        code = [cell for cell in nb.cells if cell.cell_type == "code"]
        assert all(cell.get("execution_count") for cell in code), name
        assert not [o for c in code for o in c.outputs if o.output_type == "error"], name
        images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
        assert images, f"{name} shows no picture"


@pytest.mark.parametrize("name", sorted(CASES))
def test_notebook_runs_on_tiny_settings(name, tmp_path, kernel_env):
    overrides, checks = CASES[name]
    execute(name, overrides, checks, tmp_path)
