"""FlowMOT online on the live env, frame by frame, with no file written.

The env simulates a frame, the simulated detector finds the cars in it, and
:func:`flowmot.online.track_sequence` moves FlowMOT's tracklets by the scene flow
between this scan and the last one and prints them — before the next frame is simulated.
Nothing touches the disk: no KITTI root, no flow cache.

Run::

    python examples/live_env.py --frames 20 --flow nn --lidar vlp16

Scores each frame's tracklets against the env's ground truth (boxes matched at 3D IoU
>= 0.5), so you can see the tracker lock on.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from flowmot.boxes import iou3d  # noqa: E402
from flowmot.online import TrackStep, env_frames, flow_source, track_sequence  # noqa: E402
from flowmot.track import TRACKERS, FrameDetections  # noqa: E402


def simulated_detector(env, preset: str = "pointrcnn-iid", seed: int = 0):
    """``detect(info) -> FrameDetections``: flowmot.detector's simulated detector on a frame."""
    from flowmot.detector import make_detector

    detector = make_detector(preset, seed=seed)
    ground_z = -float(env.config["lidar_height"] or env.lidar.mount_height)

    def detect(info: dict) -> FrameDetections:
        scan = info["lidar"]
        dets = detector.detect(info["boxes"], info["categories"], info["num_points"],
                               info["track_ids"], scan["points"], scan["instance"],
                               scan["ground"], ground_z=ground_z,
                               pose_world_lidar=info["ego_pose"])
        if len(dets) == 0:
            return FrameDetections.empty()
        return FrameDetections.from_boxes(dets.boxes, dets.scores, list(dets.categories))

    return detect


def track_live(n_frames: int = 20, *, env_name: str = "highway", lidar: str = "vlp16",
               flow: str = "nn", tracker: str = "flowmot", seed: int = 0,
               ) -> Iterator[tuple[TrackStep, np.ndarray]]:
    """Yield ``(step, gt_boxes)`` per live frame: the tracker's output and the truth."""
    from envs import make_lidar_env

    env = make_lidar_env(env_name, {"lidar": lidar})
    truth: list[np.ndarray] = []

    def frames():
        for frame in env_frames(env, simulated_detector(env, seed=seed), n_frames, seed=seed):
            truth.append(frame.gt_boxes)
            yield frame

    source = flow_source(flow) if TRACKERS.entry(tracker).uses_flow else None
    try:
        # all-round: the live scan is not cut to a camera's field of view
        for step in track_sequence(frames(), TRACKERS.create(tracker), source,
                                   half_fov_deg=180.0):
            yield step, truth[-1]
    finally:
        env.close()


def matched(tracks: np.ndarray, gt_boxes: np.ndarray, iou: float = 0.5) -> int:
    """Ground-truth boxes with a tracklet at 3D IoU >= ``iou``."""
    if not len(tracks) or not len(gt_boxes):
        return 0
    return int((iou3d(gt_boxes, tracks).max(axis=1) >= iou).sum())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--env", default="highway")
    parser.add_argument("--lidar", default="vlp16")
    parser.add_argument("--flow", default="nn", help="a registered flow estimator")
    parser.add_argument("--tracker", default="flowmot")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for step, gt in track_live(args.frames, env_name=args.env, lidar=args.lidar,
                               flow=args.flow, tracker=args.tracker, seed=args.seed):
        flow = "-" if step.flow is None else f"{len(step.flow)} pts"
        print(f"frame {step.index:3d}: {len(step.tracklets):2d} tracklets "
              f"(ids {sorted(step.tracklets.track_ids.tolist())}), "
              f"{matched(step.tracklets.boxes_lidar, gt)}/{len(gt)} cars covered, flow {flow}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
