"""FlowMOT end to end (read + preprocess + flow + track) for each flow estimator.

Runs ``flowmot.pipeline.track_root`` on one root with no flow cache, once per estimator,
and prints frames per second of the whole online loop and where the time went
(from each run's ``run.json`` timing). AB3DMOT (no flow) is the yardstick. The flow of
the first frame of each sequence is not needed, so ``flow ms/pair`` divides by the pairs
actually computed.

    PYTHONPATH=. python benchmarks/bench_end_to_end.py --data ROOT [--split val]
        [--flows nn icp flownet3d oracle] [--checkpoint CKPT]

e.g. a root of one 30-frame val sequence: ``flowmot simulate --out R --sequences 1
--frames 30 --val-fraction 1``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

from flowmot.pipeline import TrackConfig, track_root


def run_one(root: Path, split: str, tracker: str, flow: str | None,
            checkpoint: Path | None) -> dict:
    """Timing of one tracking run (``run.json``'s ``timing``) with no flow cache."""
    config = TrackConfig(tracker=tracker, flow=flow, checkpoint=checkpoint, split=split,
                         progress=False, use_cache=False)
    with tempfile.TemporaryDirectory() as tmp:
        result = track_root(root, Path(tmp) / "out", config)
    return result.record["timing"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="simulated or KITTI root")
    parser.add_argument("--split", default="val")
    parser.add_argument("--flows", nargs="+", default=["nn", "icp", "flownet3d", "oracle"])
    parser.add_argument("--checkpoint", type=Path, default=None, help="FlowNet3D checkpoint")
    args = parser.parse_args()

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"root {args.data} split {args.split}")
    print("| tracker | flow | frames | flow ms/pair | tracker ms/frame | read + preprocess "
          "ms/frame | end-to-end frames/s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    run_one(args.data, args.split, "ab3dmot", None, None)  # warm-up: imports, first calls
    runs = [("ab3dmot", None)] + [("flowmot", f) for f in args.flows]
    for tracker, flow in runs:
        t = run_one(args.data, args.split, tracker, flow, args.checkpoint)
        frames = max(t["frames"], 1)
        total = t["flow_s"] + t["tracker_s"] + t["preprocess_s"] + t["read_s"]
        pairs = max(t["flow_pairs_computed"], 1)
        print(f"| {tracker} | {flow or '-'} | {t['frames']} | "
              f"{1e3 * t['flow_s'] / pairs:.1f} | {t['tracker_ms_per_frame']:.1f} | "
              f"{1e3 * (t['preprocess_s'] + t['read_s']) / frames:.1f} | "
              f"{frames / total:.2f} |", flush=True)


if __name__ == "__main__":
    main()
