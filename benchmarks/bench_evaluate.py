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

With ``--real-labels DIR`` (``../shared/data/kitti-tracking-train-labels``) it
instead measures the two protocols on real KITTI labels and calibrations: a
tracker made by jittering the labelled cars (misses, box noise, an FP now
and then, PointRCNN-like scores written with 6 decimals), scored under every
protocol option, and the camera-vs-LiDAR IoU gap over all matched pairs.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from flowmot.evaluate import kitti_adapter as ka
from flowmot.evaluate.metrics import evaluate_sequences
from flowmot.evaluate.protocol import CHOICES, Protocol
from flowmot.evaluate.report import format_table, write_json
from flowmot.evaluate.synthetic import write_synthetic

VAL_FRAMES = {"0001": 447, "0006": 270, "0008": 390, "0010": 294, "0012": 78, "0013": 340,
              "0014": 106, "0015": 376, "0016": 209, "0018": 339, "0019": 1059}
# AB3DMOT's script, KITTI val Car at 3D IoU 0.25, on the 2-core VM of docs/benchmarks.md.
SCRIPT_SECONDS_CAR = 57.0


def compare_with_reference(loaded, category: str, iou: float, t_load: float,
                           t_core: float, ours, cpu: tuple[float, float]) -> None:
    """Time the literal script loop on the same records; check it agrees with ours.

    ``cpu`` is our (read + IoU, category core) CPU time: wall time on a shared
    machine moves with the load, CPU time much less.
    """
    from tests.evaluate.script_reference import script_evaluate

    data = [item.category(category) for item in loaded]
    t0, c0 = time.perf_counter(), time.process_time()
    ref = script_evaluate(data, iou)
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0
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
    print(f"  CPU time: loop {c_ref:.2f} s; ours core {cpu[1]:.2f} s ({c_ref / cpu[1]:.0f}x), "
          f"read + IoU + core {sum(cpu):.2f} s ({c_ref / sum(cpu):.1f}x the loop, "
          f"{SCRIPT_SECONDS_CAR / sum(cpu):.0f}x the script's {SCRIPT_SECONDS_CAR:.0f} s)")
    print(f"  same numbers (sAMOTA, AMOTA, AMOTP, FP, FN, IDS bit for bit): {same}")


def jittered_tracker(labels, rng):
    """Car/Van labels turned into an imperfect tracker's rows (camera frame, as written)."""
    from flowmot.kitti import TrackingRows

    keep = np.array([t in ("Car", "Van") for t in labels.type]) & (rng.uniform(0, 1, len(labels))
                                                                   < 0.92)
    r = labels.select(keep)
    n = len(r)
    base = {int(t): rng.uniform(-0.8, 10.0) for t in np.unique(r.track_id)}
    score = np.round([base[int(t)] + rng.normal(0, 0.6) for t in r.track_id], 6)
    loc = r.location + rng.normal(0, [0.12, 0.03, 0.12], (n, 3))
    dims = r.dims_hwl * rng.uniform(0.97, 1.03, (n, 3))
    ry = r.rotation_y + rng.normal(0, 0.03, n)
    bbox = r.bbox + rng.normal(0, 3.0, (n, 4))
    fp = rng.uniform(0, 1, n) < 0.05  # a false positive beside some cars, its own track
    loc_fp = loc[fp] + np.array([3.5, 0.0, 0.0])
    return TrackingRows(
        frame=np.concatenate([r.frame, r.frame[fp]]),
        track_id=np.concatenate([r.track_id + 1000, 5000 + np.arange(int(fp.sum()))]),
        type=["Car"] * (n + int(fp.sum())), truncated=np.zeros(n + int(fp.sum()), np.int64),
        occluded=np.zeros(n + int(fp.sum()), np.int64),
        alpha=np.concatenate([r.alpha, r.alpha[fp]]),
        bbox=np.concatenate([bbox, bbox[fp] + np.array([60.0, 0, 60.0, 0])]),
        dims_hwl=np.concatenate([dims, dims[fp]]), location=np.concatenate([loc, loc_fp]),
        rotation_y=np.concatenate([ry, ry[fp]]),
        score=np.concatenate([score, np.round(rng.uniform(-0.8, 3.0, int(fp.sum())), 6)]),
    )


def real_labels(labels_dir: Path, seed: int) -> None:
    """Both protocols on real KITTI labels and calibrations with a jittered-label tracker."""
    from flowmot.evaluate import CORRECTED, SCRIPT, evaluate_kitti
    from flowmot.kitti import read_calib, read_tracking, write_tracking

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        root, res = Path(tmp) / "root", Path(tmp) / "results"
        for sub in ("label_02", "calib"):
            (root / "training" / sub).mkdir(parents=True)
        seqs = sorted(p.stem for p in (labels_dir / "label_02").glob("*.txt"))
        gaps, n_pairs, cross = [], 0, {0.25: 0, 0.5: 0, 0.7: 0}
        for seq in seqs:
            for sub in ("label_02", "calib"):
                shutil.copy(labels_dir / sub / f"{seq}.txt", root / "training" / sub)
            labels = read_tracking(labels_dir / "label_02" / f"{seq}.txt")
            trk = jittered_tracker(labels, rng)
            write_tracking(res / "data" / f"{seq}.txt", trk)
            gt = labels.select(np.array([t in ("Car", "Van") for t in labels.type]))
            calib = read_calib(labels_dir / "calib" / f"{seq}.txt")
            gt, trk = (x.select(np.argsort(x.frame, kind="stable")) for x in (gt, trk))
            frames = np.union1d(gt.frame, trk.frame)

            def slices(col, frames=frames):
                return [slice(int(a), int(b)) for a, b in zip(
                    np.searchsorted(col, frames), np.searchsorted(col, frames, "right"),
                    strict=True)]

            gs, ts = slices(gt.frame), slices(trk.frame)
            cam = ka.frame_iou3d(ka.boxes_camera_axes(gt), ka.boxes_camera_axes(trk), gs, ts)
            lid = ka.frame_iou3d(gt.boxes_lidar(calib), trk.boxes_lidar(calib), gs, ts)
            for c, li in zip(cam, lid, strict=True):
                both = (c > 0) | (li > 0)
                n_pairs += int(both.sum())
                gaps.append(np.abs(c - li)[both])
                for t in cross:
                    cross[t] += int(((c >= t) != (li >= t)).sum())
        gap = np.concatenate(gaps)
        print(f"real KITTI labels + calib: {len(seqs)} training sequences, {n_pairs} overlapping "
              f"label/track pairs; |IoU camera - IoU LiDAR| max {gap.max():.4f}, mean "
              f"{gap.mean():.5f}; pairs crossing 0.25 / 0.5 / 0.7: {cross[0.25]} / "
              f"{cross[0.5]} / {cross[0.7]}")
        options = [("script", SCRIPT), ("corrected", CORRECTED)] + [
            (f"script but {k}={v[1]}", Protocol.preset("script", **{k: v[1]}))
            for k, v in CHOICES.items() if k != "frame_set"]
        for iou in (0.25, 0.7):
            rows_ = []
            for name, protocol in options:
                t0, c0 = time.perf_counter(), time.process_time()
                result = evaluate_kitti(root, res, split="all", categories=["Car"],
                                        iou_threshold=iou, with_hota=False, progress=False,
                                        protocol=protocol).results[0]
                if name == "script":
                    print(f"Car at {iou:g}, script protocol, {result.frames} real frames, "
                          f"{result.n_gt} counted labels: read + IoU + sweep "
                          f"{time.perf_counter() - t0:.2f} s wall, "
                          f"{time.process_time() - c0:.2f} s CPU")
                rows_.append((name, result.to_dict()))
            print(f"Car, 3D IoU {iou:g} (percent; FP, FN counts):")
            ref = rows_[0][1]
            for name, d in rows_:
                delta = 100 * (d["sAMOTA"] - ref["sAMOTA"])
                print(f"  {name:<34} sAMOTA {100 * d['sAMOTA']:6.2f} ({delta:+.2f})"
                      f"  AMOTA {100 * d['AMOTA']:6.2f}  AMOTP {100 * d['AMOTP']:6.2f}"
                      f"  MOTA {100 * d['MOTA']:6.2f}  FP {d['FP']:5d}  FN {d['FN']:5d}")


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
    parser.add_argument("--real-labels", type=Path, metavar="DIR",
                        help="measure the protocols on real KITTI labels instead (module doc)")
    args = parser.parse_args()
    if args.real_labels:
        real_labels(args.real_labels, args.seed)
        return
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

        t0, c0 = time.perf_counter(), time.process_time()
        ka.check_result_files(root, results, list(VAL_FRAMES))
        loaded = [ka.load_sequence(root, s, results, metric=args.metric, protocol=protocol)
                  for s in VAL_FRAMES]
        t_load, c_load = time.perf_counter() - t0, time.process_time() - c0
        print(f"read labels + results, {args.metric} IoU matrices once per frame: {t_load:.2f} s")
        out, t_core, t_of, c_of = [], 0.0, {}, {}
        for category in ka.CATEGORIES:
            t1, c1 = time.perf_counter(), time.process_time()
            data = [item.category(category) for item in loaded]
            out.append(evaluate_sequences(data, category, args.iou, args.metric,
                                          with_hota=not args.no_hota, protocol=protocol))
            t_of[category] = time.perf_counter() - t1
            c_of[category] = time.process_time() - c1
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
                                   out[list(ka.CATEGORIES).index(cat)], (c_load, c_of[cat]))


if __name__ == "__main__":
    main()
