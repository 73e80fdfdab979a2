"""`flowmot demo`: the whole testbed on a short highway scene, at 10 Hz and 5 Hz.

Simulate → FlowMOT (shipped FlowNet3D) and AB3DMOT at 10 Hz and 5 Hz →
evaluate → a paper-style table and bird's-eye-view pictures (PNG frames and
an animated GIF) of both trackers at 5 Hz, with the scene-flow arrows that
moved FlowMOT's tracklets.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from flowmot.config import RegistryChoices, option
from flowmot.experiments.steps import METRIC_KEYS, simulate, track_and_evaluate
from flowmot.flag_types import frame_count, seed_int, sequence_count
from flowmot.track import TRACKERS

#: The compared trackers; each one's name in the table is its registry label, and the one
#: that uses scene flow gets the demo's ``flow`` estimator (and the flow arrows).
TRACKER_NAMES = ("flowmot", "ab3dmot")


@dataclass
class DemoConfig:
    """``flowmot demo``'s settings (sized for a 2-core CPU in under 3 minutes): each field
    with a flag is one of the command's flags, its docstring the help (``flowmot.config``)."""

    env: str = "highway"
    """environment to simulate"""
    sequences: int = field(default=2, metadata=option(type=sequence_count))
    """simulated sequences"""
    frames: int = field(default=40, metadata=option(type=frame_count))
    """frames per sequence at 10 Hz"""
    lidar: str = "hdl64e"
    """LiDAR preset"""
    flow: str = field(default="flownet3d", metadata=option(
        choices=RegistryChoices("flowmot.flow.estimators", "ESTIMATORS", needs_truth=False),
        metavar="FLOW"))
    """FlowMOT's scene-flow estimator"""
    seed: int = field(default=0, metadata=option(type=seed_int))
    """seed of the simulation"""
    category: str = field(default="Car", metadata=option(cli=False))
    """KITTI class tracked and scored"""
    iou: float = field(default=0.25, metadata=option(cli=False))
    """3D IoU threshold of the evaluation"""
    rates: tuple[float, ...] = field(default=(10.0, 5.0), metadata=option(cli=False))
    """frame rates tracked at, Hz"""
    rerun: bool = False
    """also write a Rerun recording, DIR/recording.rrd (flowmot view; needs pip install -e
    ".[viz]")"""


def fresh_run_dir(out: Path) -> Path:
    """``out`` if it is empty or missing, else a new ``out/run-N`` (never mixes runs)."""
    if not out.exists() or not any(out.iterdir()):
        out.mkdir(parents=True, exist_ok=True)
        return out
    index = 1
    while (out / f"run-{index}").exists():
        index += 1
    run = out / f"run-{index}"
    run.mkdir(parents=True)
    return run


def run_demo(out: Path, config: DemoConfig) -> tuple[Path, dict]:
    """Run the demo into a fresh folder under ``out``; returns it and ``{(name, hz): metrics}``."""
    run = fresh_run_dir(out)
    root = run / "data"
    print(
        f"[1/3] simulating {config.sequences} x {config.frames} frames of {config.env} "
        f"traffic ({config.lidar}) into {root}"
    )
    simulate(
        root,
        env=config.env,
        sequences=config.sequences,
        frames=config.frames,
        lidar=config.lidar,
        seed=config.seed,
        val_fraction=1.0,
    )
    print("[2/3] tracking and evaluating (scene flow is cached on disk)")
    table = {}
    for hz in config.rates:
        for tracker in TRACKER_NAMES:
            name = TRACKERS.entry(tracker).label
            start = time.perf_counter()
            table[(name, hz)] = track_and_evaluate(
                root,
                run / "results" / f"{tracker}_{hz:g}hz",
                tracker,
                config.flow,
                hz,
                split="all",
                category=config.category,
                iou=config.iou,
            )
            print(f"      {name:8s} at {hz:4g} Hz done in {time.perf_counter() - start:5.1f} s")
    print("[3/3] drawing bird's-eye views")
    draw_demo_pictures(run, root, config)
    if config.rerun:
        record_demo(run, root, config)
    return run, table


def record_demo(run: Path, root: Path, config: DemoConfig) -> Path:
    """``run/recording.rrd``: the pictures' sequence and rate with both trackers, in 3D."""
    from flowmot import kitti
    from flowmot.view import open_scene
    from flowmot.view.record import record_scene

    hz = min(config.rates)
    results = [run / "results" / f"{tracker}_{hz:g}hz" for tracker in TRACKER_NAMES]
    scene = open_scene(root, results, sequence=kitti.split_sequences(root, "all")[0])
    record_scene(scene, save=run / "recording.rrd")
    return run / "recording.rrd"


def format_table(table: dict, config: DemoConfig) -> str:
    """The paper-style table: percentages for rates, counts for IDS/FRAG."""
    header = f"{'method':<9} {'rate':>6} " + " ".join(f"{k:>7}" for k in METRIC_KEYS)
    lines = [
        f"{config.category}, 3D IoU >= {config.iou:g}, simulated {config.env} "
        f"({config.sequences} x {config.frames} frames at 10 Hz)",
        header,
        "-" * len(header),
    ]
    for (name, hz), metrics in table.items():
        cells = []
        for key in METRIC_KEYS:
            value = metrics.get(key)
            if value is None:
                cells.append(f"{'-':>7}")
            elif key in ("IDS", "FRAG"):
                cells.append(f"{int(value):>7d}")
            else:
                cells.append(f"{100 * value:>7.2f}")
        lines.append(f"{name:<9} {hz:>4g}Hz " + " ".join(cells))
    return "\n".join(lines)


def draw_demo_pictures(run: Path, root: Path, config: DemoConfig, max_frames: int = 40) -> Path:
    """BEV frames of the first sequence at the lowest rate, both trackers side by side + GIF."""
    import matplotlib.pyplot as plt

    from flowmot import kitti, preprocess
    from flowmot.boxes import points_in_boxes
    from flowmot.cache import FlowCache
    from flowmot.flow.estimators import ESTIMATORS, make_estimator
    from flowmot.viz import (
        draw_boxes,
        draw_flow,
        draw_points,
        save_figure,
        setup_bev_axes,
        write_gif,
    )

    hz = min(config.rates)
    sequence = kitti.split_sequences(root, "all")[0]
    reader = kitti.KittiSequence(root, sequence, load_points=False)
    keep_every = kitti.keep_every_for_hz(hz)
    frames = kitti.downsample_frames(reader.frame_ids, keep_every).tolist()[:max_frames]
    results = {
        tracker: kitti.read_tracking(
            run / "results" / f"{tracker}_{hz:g}hz" / "data" / f"{sequence}.txt"
        )
        for tracker in TRACKER_NAMES
    }
    with_flow = next(t for t in TRACKER_NAMES if TRACKERS.entry(t).uses_flow)
    estimator = None  # a per-pair estimator (the box oracle) is not cached: no arrows for it
    if not ESTIMATORS.entry(config.flow).per_pair:
        estimator = make_estimator(config.flow)
    cache = FlowCache(root / "cache" / "scene_flow")
    half_fov = preprocess.camera_half_fov_deg(reader.calib)
    pictures = run / "pictures"
    paths, prev = [], None
    for frame_id in tqdm(frames, desc="pictures", unit="frame"):
        points = preprocess.flow_input_points(
            kitti.read_velodyne(reader.velodyne_path(frame_id)), half_fov
        )
        labels = reader.labels.at_frame(frame_id).without_dontcare().of_types(config.category)
        gt_boxes = labels.boxes_lidar(reader.calib)
        tracks_by_method = {t: rows.at_frame(frame_id) for t, rows in results.items()}
        fig, axes = plt.subplots(1, 2, figsize=(12, 6.5))
        for ax, (tracker, tracks) in zip(axes, tracks_by_method.items(), strict=True):
            setup_bev_axes(
                ax,
                x_range=(-5.0, 75.0),
                y_range=(-35.0, 35.0),
                title=f"{TRACKERS.entry(tracker).label} at {hz:g} Hz — frame {frame_id}",
            )
            draw_points(ax, points)
            draw_boxes(ax, gt_boxes, colour="k", linestyle="--", label_ids=False)
            draw_boxes(ax, tracks.boxes_lidar(reader.calib), track_ids=tracks.track_id)
            if tracker == with_flow and prev is not None and estimator is not None:
                prev_id, prev_points, prev_boxes = prev
                flow = cache.flow(estimator, sequence, prev_id, frame_id, prev_points, points)
                on_tracks = points_in_boxes(prev_points, prev_boxes) >= 0
                draw_flow(ax, prev_points, flow, mask=on_tracks, max_arrows=300)
        axes[0].plot([], [], "k--", label="ground truth")
        axes[0].plot([], [], color="crimson", label="scene flow of tracked points")
        axes[0].legend(loc="lower left", fontsize=8)
        flowmot_tracks = tracks_by_method[with_flow]
        prev = (
            frame_id,
            points,
            flowmot_tracks.boxes_lidar(reader.calib) if len(flowmot_tracks) else np.zeros((0, 7)),
        )
        paths.append(save_figure(fig, pictures / f"{sequence}_{frame_id:06d}.png", dpi=80))
    gif = write_gif(paths, pictures / f"tracks_{sequence}_{hz:g}hz.gif", fps=2.0)
    return gif
