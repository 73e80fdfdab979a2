"""Ego motion by ``flowmot.flow.odometry.Odometry`` on simulated roots against their oxts.

For every sequence of each root, the scans are cut to FlowMOT's clouds
(``flowmot.preprocess.flow_input_points``: non-ground, widened field of view) and
registered pair by pair with the odometry as ``icp`` runs it (planar: x, y, z, yaw). Prints
per sequence the pairs of each ``last_status`` and the translation error of each pair's
step against the true one (``inverse(pose_t+1) @ pose_t`` from the oxts): largest, median,
95th percentile; every pair that is flagged or off by more than ``--report`` metres is
listed with its inlier share; and the CPU milliseconds of a ``register`` call (median and
mean over the pairs: the odometry alone, clouds already read and cut). ``--drop K``
removes frame K of every sequence first (a dropped frame: the pair over the gap should be
flagged ``reinitialised``, or registered).

    PYTHONPATH=. python benchmarks/bench_odometry.py ROOT [ROOT ...] [--drop 8 14]
        [--report 0.05]

e.g. roots from ``flowmot simulate --out R --env two-way --sequences 1 --frames 20 --seed 5
--val-fraction 1`` and ``flowmot simulate --out H --sequences 2 --frames 30 --seed 21
--val-fraction 1``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from flowmot import kitti, preprocess
from flowmot.flow.odometry import Odometry


def sequence_steps(root: Path, sequence: str,
                   drop: list[int]) -> list[tuple[str, float, float, float]]:
    """(status, inlier share, translation error [m], CPU seconds) of each pair of one
    sequence."""
    reader = kitti.KittiSequence(root, sequence, load_points=False)
    frames = [k for k in range(reader.n_frames) if k not in drop]
    clouds = [preprocess.flow_input_points(kitti.read_velodyne(reader.velodyne_path(k)))
              for k in frames]
    poses = reader.poses_world_lidar[frames]
    odometry = Odometry(planar=True)
    out = []
    for k in range(len(frames) - 1):
        start = time.process_time()
        pose, _ = odometry.register(clouds[k], clouds[k + 1])
        cpu = time.process_time() - start
        true = np.linalg.inv(poses[k + 1]) @ poses[k]
        out.append((odometry.last_status, odometry.last_inlier_share,
                    float(np.linalg.norm(pose[:3, 3] - true[:3, 3])), cpu))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", type=Path)
    parser.add_argument("--drop", nargs="*", type=int, default=[], metavar="K")
    parser.add_argument("--report", type=float, default=0.05, metavar="M")
    args = parser.parse_args()
    for root in args.roots:
        errors, cpu = [], []
        for sequence in sorted(p.name for p in (root / "training" / "velodyne").iterdir()):
            steps = sequence_steps(root, sequence, args.drop)
            err = np.array([e for _, _, e, _ in steps])
            errors.extend(err)
            cpu.extend(c for *_, c in steps)
            statuses = [s for s, *_ in steps]
            counts = ", ".join(f"{s} {statuses.count(s)}" for s in sorted(set(statuses)))
            print(f"{root} {sequence}: {len(steps)} pairs ({counts}); step error max "
                  f"{err.max():.4f} median {np.median(err):.4f} m")
            for k, (status, share, error, _) in enumerate(steps):
                if status not in ("odometry", "per-pair") or error > args.report:
                    print(f"  pair {k:3d} {status:14s} inlier share {share:.3f} "
                          f"error {error:.4f} m")
        print(f"{root}: {len(errors)} pairs, step error max {max(errors):.4f}, 95th "
              f"percentile {np.percentile(errors, 95):.4f}, mean {np.mean(errors):.4f} m; "
              f"register {np.median(cpu) * 1e3:.1f} CPU ms/pair median, "
              f"{np.mean(cpu) * 1e3:.1f} mean")


if __name__ == "__main__":
    main()
