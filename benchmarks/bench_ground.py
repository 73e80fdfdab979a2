"""Ground segmenters of ``flowmot.preprocess.ground_mask``: Patchwork++ vs RANSAC.

* Real KITTI raw sample (no labels): share of points labelled ground, overall and by range,
  and milliseconds per whole scan (median; wall clock and CPU, the steadier on a shared
  machine); ``--figure`` draws a bird's-eye view of one scan in both labellings.
* Simulated roots (exact ground labels ``ground1`` in the pair files): precision, recall
  and IoU of the ground class, and the share of *object* (instance) points called ground —
  the error that pulls FlowMOT's box flow toward the ego flow.

    python benchmarks/bench_ground.py --kitti ../shared/data/kitti-raw-2011_09_26-sample \
        --sim /tmp/evsim /tmp/evint --figure docs/figures/ground_kitti.png
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from flowmot.preprocess import GROUND_METHODS, ground_mask

RANGES = ((0, 10), (10, 20), (20, 30), (30, 50), (50, 120))


def kitti(folder: Path, every: int) -> dict:
    from flowmot.kitti.raw import RawDrive

    drive = RawDrive(folder)
    out = {}
    for method in GROUND_METHODS:
        n = g = 0
        by_range = np.zeros((len(RANGES), 2))
        secs, cpu = [], []
        for i in range(0, len(drive), every):
            pts = drive.points(i)
            t0, c0 = time.perf_counter(), time.process_time()
            m = ground_mask(pts, method=method)
            secs.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            n, g = n + len(m), g + int(m.sum())
            r = np.linalg.norm(pts[:, :2], axis=1)
            for k, (lo, hi) in enumerate(RANGES):
                s = (r >= lo) & (r < hi)
                by_range[k] += [m[s].sum(), s.sum()]
        out[method] = {"share": g / n, "by_range": (by_range[:, 0] / np.maximum(by_range[:, 1], 1)),
                       "seconds": float(np.median(secs)), "cpu_seconds": float(np.median(cpu))}
    return out


def simulated(roots: list[Path], max_pairs: int) -> dict:
    from flowmot.flow.data import load_pair, pair_files

    out = {}
    for method in GROUND_METHODS:
        tp = fp = fn = obj = obj_g = 0
        for root in roots:
            for path in pair_files(root, "val")[:max_pairs]:
                pair = load_pair(path)
                pred = ground_mask(pair.pos1, method=method)
                truth = pair.ground1
                tp += int((pred & truth).sum())
                fp += int((pred & ~truth).sum())
                fn += int((~pred & truth).sum())
                if pair.instance1 is not None:
                    o = pair.instance1 >= 0
                    obj, obj_g = obj + int(o.sum()), obj_g + int((pred & o).sum())
        out[method] = {"precision": tp / max(1, tp + fp), "recall": tp / max(1, tp + fn),
                       "iou": tp / max(1, tp + fp + fn), "objects_as_ground": obj_g / max(1, obj)}
    return out


def figure(folder: Path, path: Path, index: int) -> None:
    import matplotlib.pyplot as plt

    from flowmot.kitti.raw import RawDrive
    from flowmot.viz import save_figure

    pts = RawDrive(folder).points(index)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), sharex=True, sharey=True)
    for ax, method in zip(axes, GROUND_METHODS, strict=True):
        m = ground_mask(pts, method=method)
        ax.scatter(pts[~m, 0], pts[~m, 1], s=0.2, c="tab:red", label="non-ground")
        ax.scatter(pts[m, 0], pts[m, 1], s=0.2, c="tab:green", label="ground")
        ax.set_title(f"{method}: {100 * m.mean():.1f} % of the points labelled ground")
        ax.set_aspect("equal")
        ax.set_xlim(-40, 60)
        ax.set_ylim(-40, 40)
        ax.set_xlabel("x [m] (forward)")
        ax.legend(markerscale=20, loc="lower left")
    axes[0].set_ylabel("y [m] (left)")
    fig.suptitle(f"Real KITTI raw scan {RawDrive(folder).frame_ids[index]:010d} "
                 "(2011-09-26 sample), bird's-eye view")
    save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kitti", type=Path, help="KITTI raw drive folder")
    ap.add_argument("--sim", type=Path, nargs="*", default=[], help="simulated roots")
    ap.add_argument("--every", type=int, default=4, help="KITTI: every k-th scan")
    ap.add_argument("--max-pairs", type=int, default=10, help="simulated: pairs per root")
    ap.add_argument("--figure", type=Path, help="PNG of one KITTI scan in both labellings")
    args = ap.parse_args()
    if args.kitti:
        res = kitti(args.kitti, args.every)
        head = " ".join(f"{lo}-{hi}m" for lo, hi in RANGES)
        print(f"KITTI raw {args.kitti} (every {args.every}th scan): share ground; by range {head}")
        for method, r in res.items():
            rng = " ".join(f"{100 * v:5.1f}" for v in r["by_range"])
            print(f"  {method:<10} {100 * r['share']:5.1f} %   by range: {rng}   "
                  f"{1e3 * r['seconds']:.1f} ms/scan wall, {1e3 * r['cpu_seconds']:.1f} CPU")
        if args.figure:
            figure(args.kitti, args.figure, 0)
            print(f"wrote {args.figure}")
    if args.sim:
        res = simulated(args.sim, args.max_pairs)
        print(f"simulated roots {[str(r) for r in args.sim]} ({args.max_pairs} pairs each) vs "
              "exact ground labels:")
        for method, r in res.items():
            print(f"  {method:<10} precision {100 * r['precision']:5.1f} %  recall "
                  f"{100 * r['recall']:5.1f} %  IoU {100 * r['iou']:5.1f} %  object points "
                  f"labelled ground {100 * r['objects_as_ground']:5.2f} %")


if __name__ == "__main__":
    main()
