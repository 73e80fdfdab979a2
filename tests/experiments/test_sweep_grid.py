"""Sweep grid, drop patterns, tables and curves on hand-made rows (no simulation)."""

import numpy as np
import pytest

from flowmot.errors import InputError
from flowmot.experiments.plots import aggregate, plot_sweep
from flowmot.experiments.sweep import dropped_frames, make_cells, read_table, write_table


def test_grid_size_and_ab3dmot_has_no_flow_axis():
    cells = make_cells(
        ["highway"], [1.0, 2.0], 3, [10, 5], ["none"], ["flowmot", "ab3dmot"], ["nn", "oracle"]
    )
    # 2 speeds x 3 seeds x 2 rates x (2 FlowMOT flows + 1 AB3DMOT)
    assert len(cells) == 2 * 3 * 2 * 3
    assert {c.flow for c in cells if c.tracker == "ab3dmot"} == {"-"}
    assert len({c.key for c in cells}) == len(cells)
    assert len({c.data_key for c in cells}) == 2 * 3


def test_drop_patterns():
    assert dropped_frames("none", 60) == []
    assert dropped_frames("kitti0001", 60) == [20, 21, 22, 23]
    assert dropped_frames("every7", 20) == [6, 13]
    with pytest.raises(InputError, match="kitti0001"):
        dropped_frames("sometimes", 60)


def fake_rows():
    rows = []
    for seed in range(3):
        for hz in (10.0, 5.0):
            for tracker, flow, value in (("flowmot", "nn", 0.9), ("ab3dmot", "-", 0.8)):
                drop = 0.0 if tracker == "flowmot" else (10 - hz) * 0.05
                rows.append(
                    {
                        "env": "highway",
                        "speed_scale": 1.0,
                        "seed": seed,
                        "hz": hz,
                        "drop": "none",
                        "tracker": tracker,
                        "flow": flow,
                        "sAMOTA": value - drop + 0.01 * seed,
                        "IDS": seed,
                    }
                )
    return rows


def test_aggregate_means_and_spread():
    curves = aggregate(fake_rows(), "hz", "sAMOTA", {"env": "highway"})
    xs, mean, std, n_seeds = curves["AB3DMOT"]
    assert n_seeds == 3
    np.testing.assert_allclose(xs, [5, 10])
    np.testing.assert_allclose(mean, [0.8 - 0.25 + 0.01, 0.8 + 0.01])
    np.testing.assert_allclose(std, np.std([0, 0.01, 0.02]))


def test_table_round_trip_and_plots(tmp_path):
    rows = fake_rows()
    write_table(tmp_path, rows)
    back = read_table(tmp_path / "sweep.csv")
    assert len(back) == len(rows)
    assert back[0]["sAMOTA"] == pytest.approx(rows[0]["sAMOTA"], rel=1e-5)
    paths = plot_sweep(rows, tmp_path)
    assert [p.name for p in paths] == ["sweep_highway_vs_hz.png"]
    assert paths[0].stat().st_size > 10_000


def test_results_made_with_another_checkpoint_are_stale(tmp_path):
    import json

    from flowmot.experiments.steps import results_are_stale
    from flowmot.flow import make_estimator

    current = make_estimator("nn").cache_key
    (tmp_path / "run.json").write_text(json.dumps({"resolved": {"flow_cache_key": current}}))
    assert not results_are_stale(tmp_path, "flowmot", "nn")
    (tmp_path / "run.json").write_text(json.dumps({"resolved": {"flow_cache_key": "old-key"}}))
    assert results_are_stale(tmp_path, "flowmot", "nn")
    assert not results_are_stale(tmp_path, "ab3dmot", "zero")
    assert not results_are_stale(tmp_path / "missing", "flowmot", "nn")


def test_seed_base_gives_the_seeds_asked_for():
    cells = make_cells(["highway"], [1.0], range(9173, 9175), [10], ["none"], ["ab3dmot"], ["nn"])
    assert sorted(c.seed for c in cells) == [9173, 9174]
    assert {c.data_key for c in cells} == {"highway_x1_s9173", "highway_x1_s9174"}


def test_sweep_json_records_the_seeds(tmp_path):
    import json

    write_table(tmp_path, fake_rows())
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert record["seeds"] == [0, 1, 2]
    assert len(record["cells"]) == len(fake_rows())


def _captured_figures(monkeypatch):
    import flowmot.experiments.plots as plots

    figures = []

    def keep(fig, path):
        figures.append(fig)
        return path

    monkeypatch.setattr(plots, "save_figure", keep)
    return figures


def test_plots_draw_every_drop_pattern_and_error_bars_only_with_two_seeds(tmp_path, monkeypatch):
    rows = fake_rows() + [{**r, "drop": "kitti0001", "sAMOTA": r["sAMOTA"] - 0.1}
                          for r in fake_rows() if r["seed"] == 0]
    figures = _captured_figures(monkeypatch)
    plot_sweep(rows, tmp_path)
    ax = figures[0].axes[0]
    labels = sorted(c.get_label() for c in ax.containers)
    assert labels == ["AB3DMOT, drop kitti0001", "AB3DMOT, drop none",
                      "FlowMOT (nn), drop kitti0001", "FlowMOT (nn), drop none"]
    bars = {c.get_label(): c.has_yerr for c in ax.containers}
    assert bars["AB3DMOT, drop none"] and not bars["AB3DMOT, drop kitti0001"]
    assert "1 or 3 seeds per point" in figures[0]._suptitle.get_text()


def test_one_seed_title_says_so_and_draws_no_error_bars(tmp_path, monkeypatch):
    rows = [r for r in fake_rows() if r["seed"] == 0]
    figures = _captured_figures(monkeypatch)
    plot_sweep(rows, tmp_path)
    assert figures[0]._suptitle.get_text() == "1 seed per point (no error bars)"
    assert not any(c.has_yerr for c in figures[0].axes[0].containers)
