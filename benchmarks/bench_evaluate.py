"""Time `flowmot evaluate`'s work on a KITTI-val-sized synthetic set, and compare with the script.

11 sequences with the KITTI val frame counts (3,908 frames), ~10 objects a
frame, written by :func:`flowmot.evaluate.synthetic.write_synthetic`. Prints
the time to read the files and compute the IoU matrices, the time of the
metric core per class (sweep + HOTA), and the total. Then, for one class, the
same evaluation by ``tests/evaluate/script_reference.py`` -- a literal,
pass-by-pass re-statement of AB3DMOT's script on the same similarity matrices
(so it is *faster* than the script, which also recomputes every IoU on every
pass) -- checks that both give the same numbers, and prints the speed ratio.

    PYTHONPATH=. python benchmarks/bench_evaluate.py [--metric 3d|2d] [--iou 0.25]
        [--protocol script|corrected] [--reference-category Car] [--no-reference]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.metrics import evaluate_sequences
from flowmot.evaluate.protocol import Protocol
from flowmot.evaluate.report import format_table, write_json
from flowmot.evaluate.synthetic import write_synthetic

VAL_FRAMES = {"0001": 447, "0006": 270, "0008": 390, "0010": 294, "0012": 78, "0013": 340,
              "0014": 106, "0015": 376, "0016": 209, "0018": 339, "0019": 1059}
SCRIPT_SECONDS_CAR = 57.0  # AB3DMOT's script, KITTI val Car at 3D IoU 0.25, this machine


def compare_with_reference(loaded, category: str, iou: float, t_load: float,
                           t_core: float, ours) -> None:
    """Time the literal script loop on the same records; check it agrees with ours."""
    from tests.evaluate.script_reference import script_evaluate

    data = [item.category(category) for item in loaded]
    t0 = time.perf_counter()
    ref = script_evaluate(data, iou)
    t_ref = time.perf_counter() - t0
    d = ours.to_dict()
    same = (d["sAMOTA"], d["AMOTA"], d["AMOTP"], d["FP"], d["FN"], d["IDS"]) == (
        ref["sAMOTA"], ref["AMOTA"], ref["AMOTP"], ref["best"]["FP"], ref["best"]["FN"],
        ref["best"]["IDS"])
    t_ours = t_load + t_core
    print(f"{category} at IoU {iou:g}, script protocol, on the same records:")
    print(f"  literal script loop (IoU given, sweep + best pass): {t_ref:.2f} s")
    print(f"  ours, sweep + best pass + HOTA: {t_core:.2f} s  -> {t_ref / t_core:.0f}x faster")
    print(f"  ours, read + IoU + sweep + HOTA: {t_ours:.2f} s -> {t_ref / t_ours:.1f}x the loop, "
          f"{SCRIPT_SECONDS_CAR / t_ours:.0f}x the script's {SCRIPT_SECONDS_CAR:.0f} s on real "
          "KITTI val Car")
    print(f"  same numbers (sAMOTA, AMOTA, AMOTP, FP, FN, IDS bit for bit): {same}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--metric", choices=("3d", "2d"), default="3d")
    parser.add_argument("--iou", type=float, default=0.25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects", type=float, default=13.0,
                        help="objects alive a frame, before field-of-view culling")
    parser.add_argument("--protocol", choices=("script", "corrected"), default="script")
    parser.add_argument("--reference-category", default="Car")
    parser.add_argument("--no-reference", action="store_true",
                        help="skip the literal script loop (about a minute)")
    parser.add_argument("--no-hota", action="store_true")
    parser.add_argument("--json", help="also write the metrics JSON here")
    args = parser.parse_args()
    protocol = Protocol.preset(args.protocol)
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
              f"{n_trk} result rows (written in {t_gen:.1f} s); protocol {protocol.name}")

        t0 = time.perf_counter()
        ka.check_result_files(root, results, list(VAL_FRAMES))
        loaded = [ka.load_sequence(root, s, results, metric=args.metric, protocol=protocol)
                  for s in VAL_FRAMES]
        t_load = time.perf_counter() - t0
        print(f"read labels + results, {args.metric} IoU matrices once per frame: {t_load:.2f} s")
        out, t_core, t_of = [], 0.0, {}
        for category in ka.CATEGORIES:
            t1 = time.perf_counter()
            data = [item.category(category) for item in loaded]
            out.append(evaluate_sequences(data, category, args.iou, args.metric,
                                          with_hota=not args.no_hota, protocol=protocol))
            t_of[category] = time.perf_counter() - t1
            t_core += t_of[category]
            levels = len(out[-1].sweep.recalls) if out[-1].sweep else 0
            print(f"  {category:<11} sweep ({levels} levels) + HOTA: {t_of[category]:.2f} s")
        print(format_table(out), end="")
        if args.json:
            write_json(args.json, out)
        print(f"TOTAL evaluate (read + IoU + 3 classes): {t_load + t_core:.2f} s "
              f"(target < 10 s; the original script: ~90 s)")
        if not args.no_reference and protocol.name == "script":
            cat = args.reference_category
            compare_with_reference(loaded, cat, args.iou, t_load, t_of[cat],
                                   out[list(ka.CATEGORIES).index(cat)])


if __name__ == "__main__":
    main()
