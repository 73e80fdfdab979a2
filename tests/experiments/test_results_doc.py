"""docs/results.md formatting: our rows beside the paper's, too-small categories flagged."""

from flowmot.experiments.results import format_markdown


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
    text = format_markdown({"pointrcnn-kitti": table, "pointrcnn-iid": iid},
                           "python -m flowmot.experiments.results", {"env": "highway"}, 60.0)
    assert "## Table I — Car, 10 Hz — detector `pointrcnn-kitti`" in text
    assert "## Table I — Car, 10 Hz — detector `pointrcnn-iid`" in text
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
    assert "## Table III — Pedestrian, 5 Hz" in text
    assert "too few ground-truth boxes (12)" in text
    assert "Table II —" not in text  # no 5 Hz car cells were given


def test_strict_iou_ranking_is_said_plainly():
    kitti = {("Car", 5, 0.7): {"AB3DMOT": metrics(0.40), "FlowMOT": metrics(0.45)},
             ("Car", 10, 0.7): {"AB3DMOT": metrics(0.60), "FlowMOT": metrics(0.58)}}
    iid = {("Car", 5, 0.7): {"AB3DMOT": metrics(0.40), "FlowMOT": metrics(0.30)},
           ("Car", 10, 0.7): {"AB3DMOT": metrics(0.60), "FlowMOT": metrics(0.45)}}
    text = format_markdown({"pointrcnn-kitti": kitti, "pointrcnn-iid": iid}, "cmd", {}, 1.0)
    assert ("- Car, 5 Hz, 3D IoU 0.7: FlowMOT is ahead by 5.00 with `pointrcnn-kitti`, behind "
            "by 10.00 with `pointrcnn-iid` — the ranking changes with the detector model."
            in text)
    assert "- Car, 10 Hz, 3D IoU 0.7: FlowMOT is behind by 2.00" in text
    assert "— the ranking is the same." in text
