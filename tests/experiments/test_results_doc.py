"""docs/results.md formatting: our rows beside the paper's, too-small categories flagged,
one set of tables per scene, hand-maintained sections kept."""

from pathlib import Path

import pytest

from flowmot.errors import InputError
from flowmot.experiments.results import KEPT_BEGIN, KEPT_END, format_markdown, kept_sections, main


def metrics(value, n_gt=500):
    return {
        "sAMOTA": value,
        "AMOTA": value / 2,
        "AMOTP": 0.7,
        "MOTA": value,
        "MOTP": 0.75,
        "IDS": 3,
        "FRAG": 7,
        "n_gt": n_gt,
    }


def test_tables_hold_ours_and_the_papers_numbers():
    table = {
        ("Car", 10, 0.25): {"AB3DMOT": metrics(0.9), "FlowMOT": metrics(0.8)},
        ("Pedestrian", 5, 0.25): {
            "AB3DMOT": metrics(0.5, n_gt=12),
            "FlowMOT": metrics(0.6, n_gt=12),
        },
    }
    iid = {("Car", 10, 0.25): {"AB3DMOT": metrics(0.9), "FlowMOT": metrics(0.95),
                               "FlowMOT (icp)": metrics(0.85)}}
    text = format_markdown({"highway": {"pointrcnn-kitti": table, "pointrcnn-iid": iid}},
                           "python -m flowmot.experiments.results", {"seed": 0}, 60.0)
    assert "### Table I — Car, 10 Hz — detector `pointrcnn-kitti`" in text
    assert "### Table I — Car, 10 Hz — detector `pointrcnn-iid`" in text
    assert "| FlowMOT (icp) | 0.25 | ours (sim) | 85.00 |" in text
    # the summary: FlowMOT minus AB3DMOT per detector, the paper's (90.56 - 93.28) beside
    assert "| `pointrcnn-kitti` | -10.00 | – |" in text
    assert "| `pointrcnn-iid` | +5.00 | – |" in text
    assert "| paper (KITTI, PointRCNN) | -2.72 | +12.05 |" in text
    assert "| AB3DMOT | 0.25 | ours (sim) | 90.00 | 45.00 | 70.00 | 90.00 | 75.00 | 3 | 7 |" in text
    assert (
        "| FlowMOT | 0.25 | paper (KITTI) | 90.56 | 43.51 | 76.08 | 85.13 | 79.37 | 1 | 26 |"
        in text
    )
    assert "### Table III — Pedestrian, 5 Hz" in text
    assert "too few ground-truth boxes (12)" in text
    assert "Table II —" not in text  # no 5 Hz car cells were given


def test_strict_iou_ranking_is_said_plainly():
    kitti = {("Car", 5, 0.7): {"AB3DMOT": metrics(0.40), "FlowMOT": metrics(0.45)},
             ("Car", 10, 0.7): {"AB3DMOT": metrics(0.60), "FlowMOT": metrics(0.58)}}
    iid = {("Car", 5, 0.7): {"AB3DMOT": metrics(0.40), "FlowMOT": metrics(0.30)},
           ("Car", 10, 0.7): {"AB3DMOT": metrics(0.60), "FlowMOT": metrics(0.45)}}
    text = format_markdown({"city": {"pointrcnn-kitti": kitti, "pointrcnn-iid": iid}},
                           "cmd", {}, 1.0)
    assert ("- Car, 5 Hz, 3D IoU 0.7: FlowMOT is ahead by 5.00 with `pointrcnn-kitti`, behind "
            "by 10.00 with `pointrcnn-iid` — the ranking changes with the detector model."
            in text)
    assert "- Car, 10 Hz, 3D IoU 0.7: FlowMOT is behind by 2.00" in text
    assert "— the ranking is the same." in text


def test_each_scene_has_its_own_summary_and_tables_in_the_given_order():
    city = {"pointrcnn-kitti": {("Car", 10, 0.25): {"AB3DMOT": metrics(0.90),
                                                    "FlowMOT": metrics(0.88)}}}
    highway = {"pointrcnn-kitti": {("Car", 10, 0.25): {"AB3DMOT": metrics(0.70),
                                                       "FlowMOT": metrics(0.75)}}}
    text = format_markdown({"city": city, "highway": highway}, "cmd", {}, 1.0)
    city_at, highway_at = text.index("## Scene `city`"), text.index("## Scene `highway`")
    assert city_at < highway_at
    city_part, highway_part = text[city_at:highway_at], text[highway_at:]
    for part, margin, ours in ((city_part, "-2.00", "90.00"), (highway_part, "+5.00", "70.00")):
        assert part.count("### FlowMOT minus AB3DMOT") == 1
        assert f"| `pointrcnn-kitti` | {margin} |" in part
        assert f"| AB3DMOT | 0.25 | ours (sim) | {ours} |" in part
    assert text.index("the city scene (`docs/city.md`") < text.index("highway-env's highway")


def test_hand_maintained_sections_survive_a_regeneration(tmp_path):
    kept = f"{KEPT_BEGIN}\n## KITTI replay\n\n| a | b |\n{KEPT_END}"
    page = tmp_path / "results.md"
    page.write_text(f"# old page\n\nold tables\n\n{kept}\n\nold trailing text\n")
    assert kept_sections(page) == kept
    assert kept_sections(tmp_path / "missing.md") == ""
    text = format_markdown({"city": {}}, "cmd", {}, 1.0, kept_sections(page))
    assert text.endswith(kept + "\n")
    assert "old tables" not in text and "old trailing text" not in text


@pytest.mark.parametrize(("body", "line"), [
    (f"x\n{KEPT_BEGIN}\nkept\n", 2),
    (f"x\ny\n{KEPT_END}\n", 3),
    (f"{KEPT_BEGIN}\n{KEPT_BEGIN}\n{KEPT_END}\n", 2),
])
def test_unpaired_markers_name_the_file_and_line(tmp_path, body, line):
    page = tmp_path / "results.md"
    page.write_text(body)
    with pytest.raises(InputError) as caught:
        kept_sections(page)
    assert caught.value.path == str(page) and caught.value.line == line


def test_unpaired_marker_exits_2_before_any_work(tmp_path, capsys):
    page = tmp_path / "results.md"
    page.write_text(f"{KEPT_BEGIN}\n")
    assert main(["--out", str(page), "--work", str(tmp_path / "work")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{page}:1" in err
    assert not (tmp_path / "work").exists()


def test_pedestrian_env_needs_one_scene_per_env(tmp_path, capsys):
    with pytest.raises(SystemExit) as caught:
        main(["--work", str(tmp_path), "--env", "city", "highway", "--pedestrian-env", "city"])
    assert caught.value.code == 2
    assert "--pedestrian-env: give one scene per --env (2), not 1" in capsys.readouterr().err


def test_the_committed_page_keeps_its_kitti_replay_section():
    page = Path(__file__).resolve().parents[2] / "docs" / "results.md"
    assert "## KITTI replay" in kept_sections(page)


@pytest.mark.parametrize("counts, message", [
    (["12"], "--pedestrian-sequences: give one count per --env (2), not 1"),
    (["12", "0"], "--pedestrian-sequences: must be at least 1, not 0"),
])
def test_pedestrian_sequences_are_one_positive_count_per_env(tmp_path, capsys, counts,
                                                             message):
    with pytest.raises(SystemExit) as caught:
        main(["--work", str(tmp_path), "--env", "city", "highway",
              "--pedestrian-sequences", *counts])
    assert caught.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
