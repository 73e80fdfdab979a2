"""Time `flowmot evaluate`'s work on a KITTI-val-sized synthetic set, all three classes.

11 sequences with the KITTI val frame counts (2,708 frames), ~10 objects a
frame, written by :func:`flowmot.evaluate.synthetic.write_synthetic`. Prints
the time to read the files and compute the IoU matrices, the time of the
metric core per class (sweep + HOTA), and the total.

    python benchmarks/bench_evaluate.py [--metric 3d|2d] [--iou 0.25] [--seed 0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.metrics import evaluate_sequences
from flowmot.evaluate.report import format_table, write_json
from flowmot.evaluate.synthetic import write_synthetic

VAL_FRAMES = {"0001": 447, "0006": 270, "0008": 390, "0010": 294, "0012": 78, "0013": 340,
              "0014": 106, "0015": 376, "0016": 209, "0018": 339, "0019": 1059}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--metric", choices=("3d", "2d"), default="3d")
    parser.add_argument("--iou", type=float, default=0.25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects", type=float, default=13.0,
                        help="objects alive a frame, before field-of-view culling")
    parser.add_argument("--no-hota", action="store_true")
    parser.add_argument("--json", help="also write the metrics JSON here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root, results = Path(tmp) / "root", Path(tmp) / "results"
        t0 = time.perf_counter()
        write_synthetic(root, results, VAL_FRAMES, objects_per_frame=args.objects, seed=args.seed)
        t_gen = time.perf_counter() - t0
        n_gt = sum(1 for p in (root / "training" / "label_02").glob("*.txt")
                   for line in p.open() if "DontCare" not in line)
        n_trk = sum(1 for p in (results / "data").glob("*.txt") for _ in p.open())
        print(f"synthetic set: {len(VAL_FRAMES)} sequences, {sum(VAL_FRAMES.values())} frames, "
              f"{n_gt} object labels ({n_gt / sum(VAL_FRAMES.values()):.1f} a frame) + DontCare, "
              f"{n_trk} result rows (written in {t_gen:.1f} s)")

        t0 = time.perf_counter()
        ka.check_result_files(root, results, list(VAL_FRAMES))
        loaded = [ka.load_sequence(root, s, results, metric=args.metric) for s in VAL_FRAMES]
        t_load = time.perf_counter() - t0
        print(f"read labels + results, {args.metric} IoU matrices once per frame: {t_load:.2f} s")
        out, t_core = [], 0.0
        for category in ka.CATEGORIES:
            t1 = time.perf_counter()
            data = [item.category(category) for item in loaded]
            out.append(evaluate_sequences(data, category, args.iou, args.metric,
                                          with_hota=not args.no_hota))
            dt = time.perf_counter() - t1
            t_core += dt
            levels = len(out[-1].sweep.recalls) if out[-1].sweep else 0
            print(f"  {category:<11} sweep ({levels} levels) + HOTA: {dt:.2f} s")
        print(format_table(out), end="")
        if args.json:
            write_json(args.json, out)
        print(f"TOTAL evaluate (read + IoU + 3 classes): {t_load + t_core:.2f} s "
              f"(target < 10 s; the original script: ~90 s)")


if __name__ == "__main__":
    main()
