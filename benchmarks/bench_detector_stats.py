"""detector-stats on a KITTI-val-sized root: the target is < 10 s.

Run: python benchmarks/bench_detector_stats.py   (installed project, or PYTHONPATH=.)
The root is the shared real KITTI train labels (10 sequences, 4,100 frames; KITTI val is
11 sequences, ~4,000 frames) with the default detector replayed on them (not timed).
Prints the time of reading + matching + statistics per category and for all three, and
the share spent matching, from one run (best of 3).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from bench_kitti_io import best_of  # sibling script: run from the repo root as documented

from flowmot.detector.data import load_category, replay_root
from flowmot.detector.stats import match, statistics

REAL = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
        / "kitti-tracking-train-labels")


def main() -> int:
    if not REAL.is_dir():
        print(f"skipped: {REAL} not present")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        replay_root(REAL, "pointrcnn-kitti", "bench", "train", tmp, progress=False)
        total = 0.0
        for category in ("Car", "Pedestrian", "Cyclist"):
            boxes = load_category(REAL, category, "train", "bench", tmp)
            read = best_of(lambda c=category: load_category(REAL, c, "train", "bench", tmp), 3)
            matched = best_of(lambda b=boxes: match(b), 3)
            m = match(boxes)
            summary = best_of(lambda m=m: statistics(m), 3)
            frames = sum(b.n_frames for b in boxes)
            n_labels, n_dets = len(m.det), len(m.det_tp)
            total += read + matched + summary
            print(f"{category:<10} {len(boxes)} sequences, {frames} frames, {n_labels} labels, "
                  f"{n_dets} detections: read {read:.2f} s + match {matched:.2f} s + "
                  f"statistics {summary:.2f} s = {read + matched + summary:.2f} s")
        print(f"all three categories: {total:.2f} s (target < 10 s per run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
