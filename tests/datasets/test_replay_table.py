"""The KITTI replay table rebuilt from a replayed root: re-detection and cached flow.

References: the detections the replay wrote while casting (re-detecting from the scans read
back must give the same bytes), the paper's numbers, and the first build of the table (a
rebuild after re-detection with the same preset must give the same cells without
computing any flow).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from flowmot.datasets import SimulationSettings, simulate_dataset
from flowmot.datasets.replay import ReplaySettings, redetect_replay, replay_dataset
from flowmot.errors import InputError
from flowmot.experiments import replay_table as rt

BARE = dict(guard_rails=False, buildings=False, roadside_clutter=False, terrain_roughness=0.0,
            terrain_undulation=0.0, terrain_verge=0.0)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory) -> Path:
    source = tmp_path_factory.mktemp("src") / "root"
    simulate_dataset(source, SimulationSettings(env="two-way", sequences=1, frames=24,
                                                lidar="vlp16", seed=5, val_fraction=0.0,
                                                env_config=BARE), show_progress=False)
    shutil.rmtree(source / "detection")  # else copied over the replay's own (same names)
    out = tmp_path_factory.mktemp("out") / "replay"
    replay_dataset(out, ReplaySettings(str(source), ("0000",), lidar="vlp16", world="flat"),
                   show_progress=False)
    return out


def test_redetection_gives_back_the_replays_detections(replayed, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(replayed, root)
    written = {p: p.read_bytes() for p in sorted((root / "detection").rglob("*.txt"))}
    assert len(written) == 3 and any(written.values())
    for path in written:
        path.unlink()
    scans = {p: p.read_bytes() for p in (root / "training" / "velodyne").rglob("*.bin")}
    assert redetect_replay(root, show_progress=False) == ["0000"]
    assert {p: p.read_bytes() for p in written} == written
    assert {p: p.read_bytes() for p in scans} == scans


def test_redetection_refuses_a_root_not_replayed(replayed, tmp_path):
    with pytest.raises(InputError, match="no readable dataset marker"):
        redetect_replay(tmp_path)
    source = Path(json.loads((replayed / "flowmot_dataset.json").read_text())
                  ["settings"]["source"])
    with pytest.raises(InputError, match="not a replayed root"):
        redetect_replay(source)


def test_the_rebuilt_table_reuses_the_flow_and_gives_the_same_cells(replayed, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(replayed, root)
    work = tmp_path / "work"
    first = rt.replay_table(root, work, flows=("icp",), redetect=False)
    again = rt.replay_table(root, work, flows=("icp",))  # re-detected, re-tracked
    assert again == first
    for hz in (10, 5):
        timing = json.loads((work / f"res-flowmot-icp-{hz}hz" / "run.json").read_text())["timing"]
        assert timing["flow_pairs_computed"] == 0 and timing["flow_pairs_cached"] > 0
    lines = rt.format_table(first, rt.source_name(root)).splitlines()
    cells = {line.split(" | ")[0][2:]: line.split(" | ")[2:] for line in lines[2:]}
    ours = [100 * first["FlowMOT (`icp`)"][c]["sAMOTA"] - 100 * first["AB3DMOT"][c]["sAMOTA"]
            for c in rt.CELLS]
    shown = [float(v.strip(" |").replace("−", "-")) for v in cells["FlowMOT (`icp`) − AB3DMOT"]]
    assert shown == pytest.approx(ours, abs=0.006)
    assert [float(v.strip(" |")) for v in cells["FlowMOT"]] == [90.56, 73.29, 87.30, 70.35]
    assert lines[2].split(" | ")[1] == "replay (1 train sequence)"
