"""FlowMOT online on the live env, frame by frame, with no file written.

The env simulates a frame, the simulated detector finds the cars in it, and
:func:`flowmot.online.track_sequence` moves FlowMOT's tracklets by the scene flow
between this scan and the last one and prints them — before the next frame is simulated.
Nothing touches the disk: no KITTI root, no flow cache.

Run::

    python examples/live_env.py --frames 20 --flow nn --lidar vlp16

Scores each frame's tracklets against the env's ground truth (boxes matched at 3D IoU
>= 0.5), so you can see the tracker lock on. ``--rerun`` streams each frame (scan, flow
arrows, truth, detections, tracklets) to the Rerun viewer as it is tracked
(``--rerun-save FILE.rrd`` writes it to a file instead; both need ``pip install -e
".[viz]"``; see docs/viewer.md).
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
    from flowmot.detector import GroundTruthFrame, make_detector

    detector = make_detector(preset, seed=seed)
    def detect(info: dict) -> FrameDetections:
        dets = detector.detect(GroundTruthFrame.from_env(info, env.ground_z_lidar))
        if len(dets) == 0:
            return FrameDetections.empty()
        return FrameDetections.from_boxes(dets.boxes, dets.scores, list(dets.categories))

    return detect


def track_live(n_frames: int = 20, *, env_name: str = "highway", lidar: str = "vlp16",
               flow: str = "nn", tracker: str = "flowmot", seed: int = 0,
               frames_seen: list | None = None,
               ) -> Iterator[tuple[TrackStep, np.ndarray]]:
    """Yield ``(step, gt_boxes)`` per live frame: the tracker's output and the truth.

    ``frames_seen``, if given, gets each live ``Frame`` (scan, detections, pose) appended.
    """
    from envs import make_lidar_env

    env = make_lidar_env(env_name, {"lidar": lidar})
    truth: list[np.ndarray] = []

    def frames():
        for frame in env_frames(env, simulated_detector(env, seed=seed), n_frames, seed=seed):
            truth.append(frame.gt_boxes)
            if frames_seen is not None:
                frames_seen.append(frame)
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


def view_frames(steps: Iterator[tuple[TrackStep, np.ndarray]], frames_seen: list,
                tracker: str = "flowmot") -> Iterator:
    """Each tracked live frame as a ``flowmot.view.ViewFrame`` (for the Rerun viewer)."""
    from flowmot.view import BoxSet, ViewFrame

    prev_points = None
    for step, _ in steps:
        frame = frames_seen[-1]
        xyz = np.asarray(frame.points)[:, :3]
        dets, tracks = frame.detections, step.tracklets
        # the loop asks for flow only near the tracklets: the other rows are NaN
        read = None if step.flow is None else np.isfinite(step.flow).all(axis=1)
        yield ViewFrame(
            index=step.index, points_lidar=xyz, point_values=xyz[:, 2],
            flow_origins_lidar=None if step.flow is None else prev_points[read],
            flow_vectors=None if step.flow is None else step.flow[read],
            truth=BoxSet(frame.gt_boxes, frame.gt_ids, ["Car"] * len(frame.gt_ids)),
            detections=BoxSet(dets.boxes_lidar, np.full(len(dets), -1), dets.categories,
                              dets.scores),
            tracks={tracker: BoxSet(tracks.boxes_lidar, tracks.track_ids, tracks.categories,
                                    tracks.scores)},
            pose_world_lidar=frame.pose_world_lidar)
        prev_points = step.points


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--env", default="highway")
    parser.add_argument("--lidar", default="vlp16")
    parser.add_argument("--flow", default="nn", help="a registered flow estimator")
    parser.add_argument("--tracker", default="flowmot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rerun", action="store_true", help="stream to the Rerun viewer")
    parser.add_argument("--rerun-save", type=Path, default=None, metavar="FILE.rrd",
                        help="write the Rerun recording to a file (no viewer)")
    args = parser.parse_args(argv)
    frames_seen: list = []
    steps = track_live(args.frames, env_name=args.env, lidar=args.lidar, flow=args.flow,
                       tracker=args.tracker, seed=args.seed, frames_seen=frames_seen)
    if args.rerun or args.rerun_save:
        from flowmot.errors import InputError
        from flowmot.view import require_rerun

        try:
            require_rerun()
            from flowmot.view.record import check_save_path, live_recording

            if args.rerun_save:
                check_save_path(args.rerun_save)
        except InputError as error:
            print(f"live_env: error: {error}", file=sys.stderr)
            return 2
        steps = _printed(steps)
        live_recording(view_frames(steps, frames_seen, args.tracker), save=args.rerun_save,
                       spawn=args.rerun_save is None)
        return 0
    for _ in _printed(steps):
        pass
    return 0


def _printed(steps: Iterator[tuple[TrackStep, np.ndarray]]):
    """Print one line per tracked frame, passing the steps on."""
    for step, gt in steps:
        flow = "-" if step.flow is None else f"{len(step.flow)} pts"
        print(f"frame {step.index:3d}: {len(step.tracklets):2d} tracklets "
              f"(ids {sorted(step.tracklets.track_ids.tolist())}), "
              f"{matched(step.tracklets.boxes_lidar, gt)}/{len(gt)} cars covered, flow {flow}")
        yield step, gt


if __name__ == "__main__":
    raise SystemExit(main())
