"""FlowMOT end to end (read + preprocess + flow + track) for each flow estimator.

Two inputs:

* ``--data ROOT``: a simulated or KITTI-layout root, through ``flowmot.pipeline.track_root``
  with no flow cache (as ``flowmot track --no-cache``: the online loop asks for the flow
  of the points in the tracklets' boxes only), once per estimator; its own detections.
* ``--kitti-raw DRIVE``: a KITTI raw drive (the shared sample: 40 HDL-64E scans of
  ~113 k points), through the same online loop (``flowmot.online.track_sequence``) with
  the scans read lazily from their files. A raw drive has no labels and no detections,
  so the detections are made here, before the clock starts, from the scan itself: car-
  sized clusters (DBSCAN, 0.6 m) of its non-ground points in the camera's widened view,
  each boxed by its footprint's principal axes — real objects at real places, so FlowMOT
  reads flow where real cars are. The box oracle needs labels: not run on a raw drive.

Prints frames per second of the whole loop and where the time went (wall clock: reading
the frames, preparing their clouds, flow, tracker), and frames per CPU second of the whole
run (setup included: the steadier figure on a shared machine). First, per input, the
parts of read + preprocess of one scan (the ``.bin`` read, the field-of-view crop, the
sensor-height fit, Patchwork++, dropping the ground), each timed on its own, wall clock
and CPU. AB3DMOT (no flow) is the yardstick. ``flow ms/pair`` divides by the pairs
actually computed. Estimators load what they need when they are built (the ``icp``
odometry its KISS-ICP modules), and each estimator runs once on a small random pair
before the clock starts (first-call costs of numba, torch and scipy), so neither an import
nor a first call falls inside the first timed pair.

``--cores 1`` re-runs the script under ``taskset -c 0`` with every thread pool of 1
(OpenMP, BLAS, torch): the one-core figures of docs/benchmarks.md.

    PYTHONPATH=. python benchmarks/bench_end_to_end.py --data ROOT [--kitti-raw DRIVE]
        [--split val] [--flows zero icp flownet3d oracle] [--checkpoint CKPT] [--cores 1]

e.g. ``flowmot simulate --out R --env two-way --sequences 1 --frames 20 --seed 5
--val-fraction 1`` and ``--kitti-raw ../shared/data/kitti-raw-2011_09_26-sample``.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS")


def pin(cores: int) -> None:
    """Re-execute this script on the first ``cores`` CPUs with thread pools of that size."""
    if os.environ.get("FLOWMOT_BENCH_PINNED") or shutil.which("taskset") is None:
        return
    env = {**os.environ, "FLOWMOT_BENCH_PINNED": "1",
           **{name: str(cores) for name in THREAD_VARIABLES}}
    cpus = f"0-{cores - 1}" if cores > 1 else "0"
    os.execvpe("taskset", ["taskset", "-c", cpus, sys.executable, *sys.argv], env)


def run_root(root: Path, split: str, tracker: str, flow: str | None,
             checkpoint: Path | None) -> dict:
    """Timing of one tracking run of a root (``run.json``'s ``timing``), no flow cache."""
    from flowmot.pipeline import TrackConfig, track_root

    config = TrackConfig(tracker=tracker, flow=flow, checkpoint=checkpoint, split=split,
                         progress=False, use_cache=False)
    with tempfile.TemporaryDirectory() as tmp:
        cpu = time.process_time()
        result = track_root(root, Path(tmp) / "out", config)
        cpu = time.process_time() - cpu
    return {**result.record["timing"], "cpu_s": cpu}


def cluster_detections(points, half_fov_deg: float):
    """Car-sized clusters of a scan's non-ground in-view points as detections (see the
    module docstring)."""
    import numpy as np
    from sklearn.cluster import DBSCAN

    from flowmot import preprocess
    from flowmot.track import FrameDetections

    xyz = preprocess.flow_input_points(points, half_fov_deg)
    labels = DBSCAN(eps=0.6, min_samples=8).fit_predict(xyz[:, :2]) if len(xyz) else []
    boxes = []
    for c in range(int(np.max(labels, initial=-1)) + 1):
        pts = xyz[labels == c]
        centre = pts[:, :2].mean(0)
        _, vecs = np.linalg.eigh(np.cov((pts[:, :2] - centre).T))
        yaw = float(np.arctan2(vecs[1, 1], vecs[0, 1]))
        rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
        local = (pts[:, :2] - centre) @ rot.T
        lo, hi = local.min(0), local.max(0)
        length, width = hi - lo
        height = np.ptp(pts[:, 2])
        if 2.5 <= length <= 6.0 and 1.2 <= width <= 2.6 and 0.8 <= height <= 2.5:
            mid = centre + ((lo + hi) / 2) @ rot
            z = (pts[:, 2].min() + pts[:, 2].max()) / 2
            boxes.append([mid[0], mid[1], z, length, width, height, yaw])
    return FrameDetections.from_boxes(np.array(boxes).reshape(-1, 7))


def run_raw(drive_path: Path, tracker_name: str, flow: str | None,
            checkpoint: Path | None, detections: list) -> dict:
    """Timing of one online run over a raw drive, in ``run.json``'s ``timing`` keys."""
    from flowmot.cache import FlowCache
    from flowmot.kitti.raw import RawDrive
    from flowmot.online import Frame, LoopStats, flow_source, track_sequence
    from flowmot.track import TRACKERS

    drive = RawDrive(drive_path)
    tracker = TRACKERS.create(tracker_name)
    cache = FlowCache(None)
    source = None if flow is None else flow_source(flow, cache, checkpoint=checkpoint)
    needs_points = source is not None

    def frames():
        for i, fid in enumerate(drive.frame_ids):
            yield Frame(fid, detections[i], drive.points(i)[:, :3] if needs_points else None)

    stats = LoopStats()
    cpu = time.process_time()
    for _ in track_sequence(frames(), tracker, source, sequence="raw", stats=stats):
        pass
    cpu = time.process_time() - cpu
    return {"cpu_s": cpu, "frames": tracker.timing.frames, "tracker_s": tracker.timing.tracker_s,
            "tracker_ms_per_frame": 1e3 * tracker.timing.tracker_s / max(1, len(drive)),
            "flow_s": cache.stats.compute_s, "flow_pairs_computed": cache.stats.misses,
            "preprocess_s": stats.preprocess_s, "read_s": stats.read_s}


def warm_up_estimators(flows: list[str], checkpoint: Path | None) -> None:
    """One estimate on a small random pair per estimator, untimed: on their first call in a
    process numba loads the compiled sampling kernels and torch and scipy set up their CPU
    paths (FlowNet3D: 0.38 s on one core, against 0.04 s for a later pass), which would
    otherwise fall inside the first pair the loop times."""
    import numpy as np

    from flowmot.flow.estimators import ESTIMATORS, make_estimator

    rng = np.random.default_rng(0)
    pc1 = (rng.random((2048, 3)) * [40.0, 40.0, 2.0]).astype(np.float32)
    pc2 = (pc1 + [0.5, 0.0, 0.0]).astype(np.float32)
    for name in set(flows) & set(ESTIMATORS.names(needs_truth=False, needs_labels=False)):
        make_estimator(name, checkpoint=checkpoint).estimate(pc1, pc2)


def row(label: str, tracker: str, flow: str | None, t: dict) -> str:
    frames = max(t["frames"], 1)
    total = t["flow_s"] + t["tracker_s"] + t["preprocess_s"] + t["read_s"]
    pairs = max(t["flow_pairs_computed"], 1)
    return (f"| {label} | {tracker} | {flow or '-'} | {t['frames']} | "
            f"{1e3 * t['flow_s'] / pairs:.1f} | {t['tracker_ms_per_frame']:.1f} | "
            f"{1e3 * t['read_s'] / frames:.1f} | {1e3 * t['preprocess_s'] / frames:.1f} | "
            f"{1e3 * (t['preprocess_s'] + t['read_s']) / frames:.1f} | {frames / total:.2f} | "
            f"{frames / t['cpu_s']:.2f} |")


#: The parts of reading and preparing one scan, in the order the loop runs them.
PARTS = ("read .bin", "crop + float64", "sensor height", "Patchwork++", "drop ground")


def preprocess_parts(scan_files: list[Path]) -> str:
    """Median milliseconds a scan of each part of read + preprocess, wall clock and CPU
    (the process's: on a shared machine the wall clock also counts the time other
    processes hold the core). Each part is timed on its own with the functions the loop
    calls (``read_velodyne``, then the pieces of ``preprocess.flow_input_points``), and
    then the whole ``flow_input_points``."""
    import numpy as np

    from flowmot import preprocess
    from flowmot.kitti import read_velodyne

    wall = np.zeros((len(scan_files), len(PARTS) + 1))
    cpu = np.zeros_like(wall)
    for i, path in enumerate(scan_files):
        clocks = [(time.perf_counter(), time.process_time())]
        points = read_velodyne(path)[:, :3]
        clocks.append((time.perf_counter(), time.process_time()))
        xyz = points[preprocess.expanded_fov_mask(points)].astype(np.float64)
        clocks.append((time.perf_counter(), time.process_time()))
        height = preprocess.estimate_sensor_height(xyz)
        clocks.append((time.perf_counter(), time.process_time()))
        ground = preprocess.ground_mask_patchwork(xyz, sensor_height=height)
        clocks.append((time.perf_counter(), time.process_time()))
        xyz[~ground]
        clocks.append((time.perf_counter(), time.process_time()))
        preprocess.flow_input_points(points)
        clocks.append((time.perf_counter(), time.process_time()))
        wall[i], cpu[i] = np.diff(np.array(clocks), axis=0).T

    def line(times):
        ms = 1e3 * np.median(times, axis=0)
        return (" | ".join(f"{name} {t:.1f}" for name, t in zip(PARTS, ms, strict=False))
                + f" | sum {ms[:-1].sum():.1f} (flow_input_points alone {ms[-1]:.1f})")
    return (f"wall: {line(wall)}; CPU: {line(cpu)} ms/scan, median of {len(scan_files)} "
            "scans")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="simulated or KITTI root")
    parser.add_argument("--kitti-raw", type=Path, help="KITTI raw drive folder")
    parser.add_argument("--split", default="val")
    parser.add_argument("--flows", nargs="+", default=["zero", "icp", "flownet3d", "oracle"])
    parser.add_argument("--checkpoint", type=Path, default=None, help="FlowNet3D checkpoint")
    parser.add_argument("--cores", type=int, default=0,
                        help="pin to this many CPUs with thread pools of that size (0: as is)")
    args = parser.parse_args()
    if args.data is None and args.kitti_raw is None:
        parser.error("give --data ROOT and/or --kitti-raw DRIVE")
    if args.cores > 0:
        pin(args.cores)
        import torch
        torch.set_num_threads(args.cores)

    from flowmot.kitti.raw import RawDrive

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs "
          f"({affinity} usable here), load {os.getloadavg()[0]:.1f}; "
          f"threads {os.environ.get('OMP_NUM_THREADS', 'default')}")
    raw = RawDrive(args.kitti_raw) if args.kitti_raw is not None else None
    for name, files in (("data", sorted(args.data.glob("*/velodyne/*/*.bin")) if args.data
                         else []),
                        ("kitti-raw", [raw.scan_path(i) for i in range(len(raw))] if raw
                         else [])):
        if files:
            print(f"read + preprocess parts ({name}): {preprocess_parts(files)}", flush=True)
    print("| input | tracker | flow | frames | flow ms/pair | tracker ms/frame | "
          "read ms/frame | preprocess ms/frame | read + preprocess ms/frame | "
          "end-to-end frames/s | frames per CPU s |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    runs = [("ab3dmot", None)] + [("flowmot", f) for f in args.flows]
    warm_up_estimators(args.flows, args.checkpoint)
    if args.data is not None:
        for tracker, flow in (("ab3dmot", None), ("flowmot", "zero")):  # warm-up: imports,
            run_root(args.data, args.split, tracker, flow, None)  # first calls, file cache
        for tracker, flow in runs:
            t = run_root(args.data, args.split, tracker, flow, args.checkpoint)
            print(row(args.data.name, tracker, flow, t), flush=True)
    if args.kitti_raw is not None:
        from flowmot import preprocess

        drive = RawDrive(args.kitti_raw)
        start = time.perf_counter()
        detections = [cluster_detections(drive.points(i)[:, :3], preprocess.KITTI_HALF_FOV_DEG)
                      for i in range(len(drive))]
        print(f"(raw drive: {sum(len(d) for d in detections)} car-sized clusters in "
              f"{len(drive)} scans as detections, {time.perf_counter() - start:.1f} s, "
              "not timed below)", flush=True)
        for tracker, flow in runs:
            if flow == "oracle":
                continue  # needs labels
            t = run_raw(args.kitti_raw, tracker, flow, args.checkpoint, detections)
            print(row(args.kitti_raw.name, tracker, flow, t), flush=True)


if __name__ == "__main__":
    main()
