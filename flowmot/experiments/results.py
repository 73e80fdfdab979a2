"""Regenerate ``docs/results.md``: our versions of the paper's Tables I-III on simulated data.

Run::

    python -m flowmot.experiments.results --out docs/results.md

One set of tables per scene (``--env``; the first, ``city``, is the scene calibrated to
KITTI's train labels, then ``highway``), each under its own folder of ``--work``. Per
scene it simulates a benchmark root per detector preset (the same scans; only the
detections differ), tracks it with FlowMOT (one row per ``--flow`` estimator; the first
is the shipped FlowNet3D checkpoint by default) and AB3DMOT at 10 Hz and 5 Hz (even
frames, as the paper), evaluates Car at 3D IoU 0.25 and 0.7 and Pedestrian at 0.25
(when the scene's pedestrian root has pedestrians), and writes the tables with the
paper's KITTI numbers beside them, one set per detector preset, and a summary of
FlowMOT's margin over AB3DMOT per detector.

Sections of the existing ``--out`` page between :data:`KEPT_BEGIN` and :data:`KEPT_END`
(written by hand from other commands, such as the KITTI replay table) are carried over
verbatim to the end of the regenerated page.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

from flowmot.errors import InputError
from flowmot.experiments.steps import simulate, track_and_evaluate
from flowmot.io import atomic_write_text, json_text
from flowmot.track import TRACKERS

#: The paper's KITTI val numbers (Zhai et al., Tables I-III): sAMOTA, AMOTA, AMOTP, MOTA
#: [, MOTP, IDS, FRAG] in percent / counts.
PAPER = {
    ("Car", 10, 0.25): {
        "AB3DMOT": (93.28, 45.43, 77.41, 86.24, 78.43, 0, 15),
        "FlowMOT": (90.56, 43.51, 76.08, 85.13, 79.37, 1, 26),
    },
    ("Car", 10, 0.7): {
        "AB3DMOT": (69.81, 27.26, 67.00, 57.06, 82.43, 0, 157),
        "FlowMOT": (73.29, 29.51, 67.06, 62.67, 82.25, 1, 249),
    },
    ("Car", 5, 0.25): {
        "AB3DMOT": (82.98, 36.83, 69.77, 74.55),
        "FlowMOT": (87.30, 40.34, 74.22, 80.11),
    },
    ("Car", 5, 0.7): {
        "AB3DMOT": (56.71, 18.96, 58.00, 45.25),
        "FlowMOT": (70.35, 27.23, 65.20, 59.72),
    },
    ("Pedestrian", 10, 0.25): {
        "AB3DMOT": (75.85, 31.04, 55.53, 70.90),
        "FlowMOT": (77.11, 31.50, 55.04, 69.02),
    },
    ("Pedestrian", 5, 0.25): {
        "AB3DMOT": (62.53, 20.91, 44.50, 57.90),
        "FlowMOT": (74.58, 29.73, 53.23, 66.97),
    },
}
#: Fewer ground-truth boxes than this make a table row meaningless (reported as such).
MIN_GT_BOXES = 100
COLUMNS = ("sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG")
#: table name -> (tracker, flow estimator; a tracker without flow ignores its estimator)
METHODS = {"AB3DMOT": ("ab3dmot", "zero"), "FlowMOT": ("flowmot", "flownet3d")}
#: scene (``--env``) -> the scene simulated for its Pedestrian tables: the city has people
#: on its pavements; highway-env's highways have few beside them, so the intersection's.
PEDESTRIAN_ENV = {"city": "city", "highway": "intersection"}
#: Markers around a hand-maintained section that a regeneration keeps verbatim.
KEPT_BEGIN = "<!-- kept by flowmot.experiments.results: begin -->"
KEPT_END = "<!-- kept by flowmot.experiments.results: end -->"
#: Wall-clock minutes the default invocation's work took on a fresh ``--work`` (both
#: scenes, both detector presets, both flows): one process, on a 2-core CPU with one
#: other single-process job beside it (load average about 2-3).
FRESH_RUN_MINUTES = 12.5
SCENES = {
    "city": "the city scene (`docs/city.md`: streets with parked cars on both sides, "
            "pedestrians on the pavements, cyclists, signalised junctions where the ego "
            "queues; calibrated to KITTI's train-label statistics)",
    "highway": "highway-env's highway traffic, with the Pedestrian tables from a second "
               "root of the intersection scene",
}


def _has_category(root: Path, category: str) -> bool:
    labels = sorted((root / "training" / "label_02").glob("*.txt"))
    return any(f" {category} " in path.read_text() for path in labels)


def method_name(tracker_name: str, flow: str, first_flow: str) -> str:
    """Table row name: ``FlowMOT`` for the first flow estimator, ``FlowMOT (icp)`` for others."""
    return tracker_name if flow == first_flow else f"{tracker_name} ({flow})"


def run_tables(
    work: Path, sim_flags: dict, flows: tuple[str, ...] = ("flownet3d",),
    pedestrian_env: str = "intersection", detector: str | None = None,
    pedestrian_sequences: int | None = None,
) -> dict:
    """Simulate, track and evaluate every table cell; returns ``{(cat, hz, iou): {name: m}}``.

    Cars come from ``sim_flags["env"]``; pedestrians from a second root of
    ``pedestrian_env`` (highway-env's highways have few people beside them), with
    ``pedestrian_sequences`` sequences (default: as many as the Car root): a city street
    carries about 0.3 labelled pedestrians a frame (KITTI's train labels), so its tables
    need more frames than the Car ones to reach ``MIN_GT_BOXES``. ``detector``
    (default: the simulator's) names the roots; the flow cache is shared between the
    roots of different detectors (same scans).
    """
    tag = "" if detector is None else f"_{detector}"
    roots = {"Car": simulate(work / f"data{tag}", **sim_flags, detector=detector)}
    car_sequences = sim_flags.get("sequences", 4)
    ped_sequences = car_sequences if pedestrian_sequences is None else pedestrian_sequences
    if pedestrian_env == sim_flags.get("env") and ped_sequences == car_sequences:
        roots["Pedestrian"] = roots["Car"]
    else:
        name = f"data_{pedestrian_env}" + (
            "" if ped_sequences == car_sequences else f"_{ped_sequences}seq")
        roots["Pedestrian"] = simulate(work / f"{name}{tag}", **{
            **sim_flags, "env": pedestrian_env, "sequences": ped_sequences},
            detector=detector)
    caches = {"Car": work / "cache" / sim_flags.get("env", "highway"),
              "Pedestrian": work / "cache" / pedestrian_env}
    cells = [("Car", hz, iou) for hz in (10, 5) for iou in (0.25, 0.7)]
    if _has_category(roots["Pedestrian"], "Pedestrian"):
        cells += [("Pedestrian", hz, 0.25) for hz in (10, 5)]
    table = {}
    for category, hz, iou in cells:
        root = roots[category]
        for base_name, (tracker, tracker_flow) in METHODS.items():
            uses_flow = TRACKERS.entry(tracker).uses_flow
            for flow in flows if uses_flow else (tracker_flow,):
                name = method_name(base_name, flow, flows[0]) if uses_flow else base_name
                results = work / "results" / f"{root.name}_{tracker}_{flow}_{category}_{hz}hz"
                metrics = track_and_evaluate(root, results, tracker, flow, hz, split="val",
                                             category=category, iou=iou,
                                             cache=caches[category])
                table.setdefault((category, hz, iou), {})[name] = metrics
    return table


def _fmt(metric: str, value) -> str:
    if value is None:
        return "–"
    return f"{value:d}" if metric in ("IDS", "FRAG") else f"{100 * value:.2f}"


TITLES = {
    ("Car", 10): "Table I — Car, 10 Hz",
    ("Car", 5): "Table II — Car, 5 Hz (even frames)",
    ("Pedestrian", 10): "Table III — Pedestrian, 10 Hz",
    ("Pedestrian", 5): "Table III — Pedestrian, 5 Hz",
}


def format_markdown(scenes: dict, command: str, sim_flags: dict, seconds: float,
                    kept: str = "") -> str:
    """The results page: ``scenes`` maps a scene (``--env``) to ``{detector preset:
    run_tables' result}``, in page order; ``kept`` (hand-maintained sections, markers
    included) goes verbatim at the end."""
    lines = [
        "# Results: the paper's tables on the simulated benchmark",
        "",
        f"Regenerate with `{command}` "
        f"({seconds / 60:.1f} min for this invocation — finished steps in `--work` are reused; "
        f"a fresh `--work` took {FRESH_RUN_MINUTES:.1f} min with both scenes, both detectors "
        "and both flows, one process on a 2-core CPU with one other job beside it "
        f"(load average about 2-3), {platform.processor() or platform.machine()}, "
        f"{platform.python_version()}). Simulation, per scene (Car; Pedestrian from the "
        "scene's `--pedestrian-env` root of `--pedestrian-sequences` sequences): "
        + ", ".join(f"`--{k.replace('_', '-')} {v}`" for k, v in sim_flags.items())
        + ". Our numbers come from the tracking pipeline + `flowmot evaluate` (AB3DMOT's "
        "script protocol, its default) on the simulated val split; the paper's are KITTI val "
        "with PointRCNN detections, shown for reference.",
        "",
        "**What differs from the paper.** The scans are ray-cast with a simulated KITTI-like "
        "HDL-64E (`docs/lidar_sim.md`) from simulated traffic, not KITTI's drives: "
        + "; then ".join(f"`{scene}`, {SCENES.get(scene, 'the ' + scene + ' scene')}"
                         for scene in scenes)
        + ". Detections come from our simulated detectors (`docs/detector.md`): the default "
        "`pointrcnn-kitti` (stateful: box errors that persist, misses in runs, false "
        "positives that return; calibrated to PointRCNN's KITTI statistics) and, for "
        "comparison, the i.i.d. `pointrcnn-iid`; FlowNet3D is our pure-PyTorch "
        "re-implementation with the shipped checkpoint trained on simulated flow "
        "(`docs/flow.md`), where the paper used the FlyingThings3D-trained original; `icp` is "
        "the training-free estimator; both take the ego's motion from the scan odometry; "
        "the ground is labelled by Patchwork++, not RandLA-Net. Absolute numbers are "
        "therefore not the paper's; the comparison that transfers is FlowMOT against "
        "AB3DMOT on the same data, and each tracker's drop from 10 Hz to 5 Hz.",
        "",
    ]
    for scene, tables in scenes.items():
        lines += [f"## Scene `{scene}`", ""]
        lines += _summary_lines(tables)
        lines += _scene_tables(tables)
    if kept:
        lines += [kept, ""]
    return "\n".join(lines)


def _scene_tables(tables: dict) -> list[str]:
    """Tables I-III of one scene, one set per detector preset."""
    lines = []
    for detector, table in tables.items():
        for (category, hz), title in TITLES.items():
            keys = [k for k in table if k[0] == category and k[1] == hz]
            if not keys:
                continue
            lines += [
                f"### {title} — detector `{detector}`",
                "",
                "| method | 3D IoU | source | " + " | ".join(COLUMNS) + " |",
                "| --- | --- | --- | " + " | ".join("---:" for _ in COLUMNS) + " |",
            ]
            for key in sorted(keys, key=lambda k: k[2]):
                lines += _table_rows(key, table[key])
            lines += _comparison_lines(table, keys)
            lines.append("")
    return lines


def _table_rows(key: tuple, cell: dict) -> list[str]:
    """Our row per method, each followed by the paper's where it has one."""
    rows = []
    for name, metrics in cell.items():
        n_gt = metrics.get("n_gt", MIN_GT_BOXES)
        if n_gt < MIN_GT_BOXES:
            ours = [f"too few ground-truth boxes ({n_gt})"] + [""] * (len(COLUMNS) - 1)
        else:
            ours = [_fmt(c, metrics.get(c)) for c in COLUMNS]
        rows.append(f"| {name} | {key[2]:g} | ours (sim) | " + " | ".join(ours) + " |")
        paper = PAPER.get(key, {}).get(name)
        if paper:
            cells = [f"{v:.2f}" if i < 5 else str(v) for i, v in enumerate(paper)]
            cells += ["–"] * (len(COLUMNS) - len(cells))
            rows.append(f"| {name} | {key[2]:g} | paper (KITTI) | " + " | ".join(cells) + " |")
    return rows


def _summary_lines(tables: dict) -> list[str]:
    """FlowMOT's sAMOTA minus AB3DMOT's, per detector and table cell (the paper's beside)."""
    keys = sorted({k for t in tables.values() for k in t}, key=lambda k: (k[0], -k[1], k[2]))
    if not keys:
        return []
    head = " | ".join(f"{c} {hz} Hz IoU {iou:g}" for c, hz, iou in keys)
    lines = ["### FlowMOT minus AB3DMOT, sAMOTA points, per detector", "",
             f"| detector | {head} |", "| --- | " + " | ".join("---:" for _ in keys) + " |"]
    for detector, table in tables.items():
        cells = []
        for key in keys:
            ours, base = table.get(key, {}).get("FlowMOT"), table.get(key, {}).get("AB3DMOT")
            ok = ours and base and min(ours.get("n_gt", 0), base.get("n_gt", 0)) >= MIN_GT_BOXES
            cells.append(f"{100 * (ours['sAMOTA'] - base['sAMOTA']):+.2f}" if ok else "–")
        lines.append(f"| `{detector}` | " + " | ".join(cells) + " |")
    paper = []
    for key in keys:
        p = PAPER.get(key, {})
        paper.append(f"{p['FlowMOT'][0] - p['AB3DMOT'][0]:+.2f}" if len(p) == 2 else "–")
    lines += ["| paper (KITTI, PointRCNN) | " + " | ".join(paper) + " |", ""]
    return lines + _ranking_lines(tables, [k for k in keys if k[2] >= 0.7])


def _ranking_lines(tables: dict, keys: list) -> list[str]:
    """Plainly, per strict-IoU cell: does the FlowMOT-vs-AB3DMOT ranking depend on the
    detector model?"""
    if len(tables) < 2 or not keys:
        return []
    out = []
    for key in keys:
        margins = {}
        for detector, table in tables.items():
            ours, base = table.get(key, {}).get("FlowMOT"), table.get(key, {}).get("AB3DMOT")
            if ours and base:
                margins[detector] = 100 * (ours["sAMOTA"] - base["sAMOTA"])
        if len(margins) < 2:
            continue
        said = ", ".join(f"{'ahead' if m > 0 else 'behind'} by {abs(m):.2f} with `{d}`"
                         for d, m in margins.items())
        verdict = ("the ranking changes with the detector model"
                   if len({m > 0 for m in margins.values()}) > 1 else "the ranking is the same")
        out.append(f"- {key[0]}, {key[1]} Hz, 3D IoU {key[2]:g}: FlowMOT is {said} — {verdict}.")
    return ["**Strict IoU: does the ranking change?**", "", *out, ""] if out else []


def _comparison_lines(table: dict, keys: list) -> list[str]:
    """One sentence per IoU threshold: FlowMOT's sAMOTA and IDS against AB3DMOT's."""
    out = []
    for key in sorted(keys, key=lambda k: k[2]):
        ours, base = table[key].get("FlowMOT"), table[key].get("AB3DMOT")
        if not ours or not base or min(ours.get("n_gt", 0), base.get("n_gt", 0)) < MIN_GT_BOXES:
            continue
        diff = 100 * (ours["sAMOTA"] - base["sAMOTA"])
        out.append(
            f"At IoU {key[2]:g}: FlowMOT's sAMOTA is {diff:+.2f} points against "
            f"AB3DMOT's; ID switches {ours['IDS']} vs {base['IDS']}."
        )
    return [" ".join(out)] if out else []


def kept_sections(path: Path) -> str:
    """The hand-maintained sections of an existing page, markers included ('' if none).

    Raises:
        InputError: a begin marker without its end marker (or the reverse).
    """
    if not path.exists():
        return ""
    kept, start = [], None
    lines = path.read_text().splitlines()
    for number, line in enumerate(lines, start=1):
        if line.strip() == KEPT_BEGIN:
            if start is not None:
                raise InputError(f"a second {KEPT_BEGIN} before {KEPT_END}", path, number)
            start = number
        elif line.strip() == KEPT_END:
            if start is None:
                raise InputError(f"{KEPT_END} without {KEPT_BEGIN} before it", path, number)
            kept.append("\n".join(lines[start - 1:number]))
            start = None
    if start is not None:
        raise InputError(f"{KEPT_BEGIN} without {KEPT_END} after it", path, start)
    return "\n\n".join(kept)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    parser.add_argument(
        "--work",
        type=Path,
        default=Path("results-work"),
        help="folder for the simulated roots, flow caches and tracker results "
             "(one subfolder per scene)",
    )
    parser.add_argument("--env", nargs="+", default=list(PEDESTRIAN_ENV),
                        help="scenes, one set of tables each, in page order")
    parser.add_argument("--sequences", type=int, default=6)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--flow", nargs="+", default=["flownet3d", "icp"],
                        help="FlowMOT's estimators, one row each (the first is 'FlowMOT')")
    parser.add_argument("--detector", nargs="+", default=["pointrcnn-kitti", "pointrcnn-iid"],
                        help="simulated detector presets, one set of tables each")
    parser.add_argument(
        "--pedestrian-env", nargs="+", default=None,
        help="per --env, the scene simulated for its Pedestrian tables (default: "
             + ", ".join(f"{k} -> {v}" for k, v in PEDESTRIAN_ENV.items())
             + ", other scenes -> intersection)",
    )
    parser.add_argument(
        "--pedestrian-sequences", type=int, nargs="+", default=None,
        help="per --env, the sequences of its Pedestrian tables' root (default: --sequences)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    pedestrian_envs = args.pedestrian_env or [PEDESTRIAN_ENV.get(e, "intersection")
                                              for e in args.env]
    if len(pedestrian_envs) != len(args.env):
        parser.error(f"--pedestrian-env: give one scene per --env ({len(args.env)}), "
                     f"not {len(pedestrian_envs)}")
    pedestrian_sequences = args.pedestrian_sequences or [args.sequences] * len(args.env)
    if len(pedestrian_sequences) != len(args.env):
        parser.error(f"--pedestrian-sequences: give one count per --env ({len(args.env)}), "
                     f"not {len(pedestrian_sequences)}")
    for flag, value in (("sequences", args.sequences),
                        *(("pedestrian-sequences", n) for n in pedestrian_sequences)):
        if value < 1:
            parser.error(f"--{flag}: must be at least 1, not {value}")
    try:
        kept = kept_sections(args.out)
    except InputError as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    sim_flags = {"sequences": args.sequences, "frames": args.frames, "seed": args.seed}
    start = time.perf_counter()
    scenes = {
        env: {detector: run_tables(args.work / env, {"env": env, **sim_flags},
                                   flows=tuple(args.flow), pedestrian_env=ped_env,
                                   detector=detector, pedestrian_sequences=ped_sequences)
              for detector in args.detector}
        for env, ped_env, ped_sequences in zip(args.env, pedestrian_envs, pedestrian_sequences,
                                               strict=True)
    }
    flags = {"env": args.env, "pedestrian_env": pedestrian_envs, **sim_flags,
             "flow": args.flow, "detector": args.detector}
    if args.pedestrian_sequences is not None:
        flags["pedestrian_sequences"] = pedestrian_sequences
    command = "python -m flowmot.experiments.results " + " ".join(
        f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
        for k, v in flags.items())
    text = format_markdown(scenes, command, sim_flags, time.perf_counter() - start, kept)
    atomic_write_text(args.out, text)
    atomic_write_text(args.work / "results.json", json_text(
        {env: {d: {"|".join(map(str, k)): v for k, v in t.items()} for d, t in tables.items()}
         for env, tables in scenes.items()}, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
