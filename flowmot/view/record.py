"""Log :class:`~flowmot.view.scene.ViewFrame` objects to a Rerun recording.

The module that logs with ``rerun`` (the ``viz`` extra; :func:`flowmot.view.require_rerun`
only probes for it); it is imported when a recording is made, never by the commands that
do not view. Entities,
all on the ``frame`` sequence timeline (the KITTI frame id)::

    world                         right-handed, z up (oxts: the first frame's IMU pose)
    world/ego                     Transform3D: world from LiDAR, per frame
    world/ego/scan                Points3D, coloured by --colour
    world/ego/flow                Arrows3D: FlowMOT's flow into this frame, by magnitude
    world/ego/truth               Boxes3D + track_id        (label_02, DontCare dropped)
    world/ego/detections          Boxes3D + score
    world/ego/tracks/<RESULTS>    Boxes3D + track_id, score (one colour per track id)
    world/ego/camera              Transform3D + Pinhole: image_02's frustum (static)
    world/trails/<RESULTS>        LineStrips3D: each live tracklet's past centres, world
    world/ego_path                LineStrips3D: the whole ego path (static)

Boxes carry their ids and scores as extra ``track_id`` / ``score`` components, so a
recording read back (``rerun.chunk.RrdReader``) can be checked against the files.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flowmot.errors import InputError
from flowmot.io import check_output_file
from flowmot.view.colours import track_rgb, value_rgb
from flowmot.view.scene import BoxSet, Scene, ViewFrame, ViewOptions, scene_frames

#: The recording's timeline (KITTI frame ids).
TIMELINE = "frame"
_TRUTH_RGB = (235, 235, 235)
_DETECTION_RGB = (255, 200, 0)


def blueprint(fps: float = 10.0) -> rrb.Blueprint:
    """A 3D view of the world that follows the ego car from behind and above, the time
    panel on the frame timeline (played at ``fps``), the side panels folded away."""
    return rrb.Blueprint(
        rrb.Spatial3DView(
            origin="world", name="FlowMOT",
            eye_controls=rrb.EyeControls3D(position=[-25.0, 0.0, 18.0],
                                           look_target=[15.0, 0.0, 0.0],
                                           eye_up=[0.0, 0.0, 1.0],
                                           tracking_entity="world/ego"),
        ),
        rrb.TimePanel(timeline=TIMELINE, fps=fps, state="expanded"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


class FrameLogger:
    """Logs frames to a recording stream, keeping the tracklet trails between frames.

    Args:
        recording: the stream (a file, a spawned viewer, memory).
        colour: the scan colouring (``ViewOptions.colour``).
        trail: past centres kept per tracklet [frames].
    """

    def __init__(self, recording: rr.RecordingStream, colour: str = "height",
                 trail: int = 20) -> None:
        self.rec, self.colour, self.trail = recording, colour, trail
        self._trails: dict[str, dict[int, deque]] = {}
        self._last_seen: dict[str, dict[int, int]] = {}
        rr.set_log_time_enabled(False, recording=recording)  # one timeline: the frame id
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def log_camera(self, calib) -> None:
        """image_02's frustum (static): the rectified camera placed by the calib."""
        lidar_from_cam = calib.cam_to_velo
        width, height = calib.image_size
        self.rec.log("world/ego/camera", rr.Transform3D(
            translation=lidar_from_cam[:3, 3], mat3x3=lidar_from_cam[:3, :3]), static=True)
        self.rec.log("world/ego/camera", rr.Pinhole(
            image_from_camera=calib.P2[:, :3], resolution=[width, height],
            camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=4.0), static=True)

    def log_ego_path(self, poses_world_lidar: np.ndarray) -> None:
        """The whole ego path as one static line (world frame)."""
        self.rec.log("world/ego_path", rr.LineStrips3D(
            [np.asarray(poses_world_lidar)[:, :3, 3]], colors=[(80, 220, 120)], radii=0.08),
            static=True)

    def log_frame(self, frame: ViewFrame) -> None:
        """Everything of one frame at ``frame.index`` on the timeline."""
        rec = self.rec
        rec.set_time(TIMELINE, sequence=int(frame.index))
        pose = frame.pose_world_lidar
        rec.log("world/ego", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
        rec.log("world/ego/scan", rr.Points3D(
            frame.points_lidar.astype(np.float32),
            colors=value_rgb(frame.point_values, self.colour), radii=0.03))
        if frame.flow_vectors is not None:
            magnitude = np.linalg.norm(frame.flow_vectors, axis=1)
            rec.log("world/ego/flow", rr.Arrows3D(
                origins=frame.flow_origins_lidar.astype(np.float32),
                vectors=frame.flow_vectors.astype(np.float32),
                colors=value_rgb(magnitude, "flow"), radii=0.02))
        else:
            rec.log("world/ego/flow", rr.Arrows3D(vectors=np.zeros((0, 3), np.float32)))
        if frame.truth is not None:
            self._log_boxes("world/ego/truth", frame.truth, _TRUTH_RGB,
                            [f"{t} {i}" for t, i in zip(frame.truth.types, frame.truth.ids,
                                                       strict=True)])
        if frame.detections is not None:
            d = frame.detections
            self._log_boxes("world/ego/detections", d, _DETECTION_RGB,
                            [f"{s:.2f}" for s in d.scores], with_ids=False)
        for name, tracks in frame.tracks.items():
            colours = np.array([track_rgb(i) for i in tracks.ids], np.uint8).reshape(-1, 3)
            self._log_boxes(f"world/ego/tracks/{name}", tracks, colours,
                            [f"{i} {t}" for i, t in zip(tracks.ids, tracks.types, strict=True)])
            self._log_trails(name, tracks, pose, int(frame.index))

    def _log_boxes(self, path: str, boxes: BoxSet, colours, labels: list[str],
                   with_ids: bool = True) -> None:
        b = np.asarray(boxes.boxes_lidar, np.float64).reshape(-1, 7)
        half_yaw = 0.5 * b[:, 6]
        quaternions = np.stack([np.zeros(len(b)), np.zeros(len(b)), np.sin(half_yaw),
                                np.cos(half_yaw)], axis=1)  # x, y, z, w about +z
        extra = {"score": np.asarray(boxes.scores, np.float64)} \
            if boxes.scores is not None else {}
        if with_ids:
            extra["track_id"] = np.asarray(boxes.ids, np.int64)
        colours = np.broadcast_to(np.asarray(colours, np.uint8), (len(b), 3))
        self.rec.log(path, rr.Boxes3D(centers=b[:, :3], half_sizes=0.5 * b[:, 3:6],
                                      quaternions=quaternions, colors=colours, labels=labels,
                                      radii=0.04),
                     rr.AnyValues(**extra))

    def _log_trails(self, name: str, tracks: BoxSet, pose: np.ndarray, index: int) -> None:
        """The last ``trail`` centres of each tracklet of this frame (world frame). A trail
        outlives frames without the id (a 5 Hz run seen at 10 Hz, a miss) and is dropped
        ``trail`` frames after the id was last seen."""
        trails = self._trails.setdefault(name, {})
        seen = self._last_seen.setdefault(name, {})
        centres_world = tracks.boxes_lidar[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        for track_id, centre in zip(tracks.ids.tolist(), centres_world, strict=True):
            trails.setdefault(track_id, deque(maxlen=self.trail)).append(centre)
            seen[track_id] = index
        for track_id in [i for i, last in seen.items() if index - last > self.trail]:
            del trails[track_id], seen[track_id]
        ids = [i for i in tracks.ids.tolist() if len(trails[i]) > 1]
        self.rec.log(f"world/trails/{name}", rr.LineStrips3D(
            [np.array(trails[i]) for i in ids], colors=[track_rgb(i) for i in ids],
            radii=0.06), rr.AnyValues(track_id=np.asarray(ids, np.int64)))


@dataclass(frozen=True)
class RecordStats:
    """What :func:`record_scene` wrote: frames, seconds, bytes of the file (0: no file),
    and the last frame recorded (for a picture of it)."""

    frames: int
    seconds: float
    bytes: int
    last: ViewFrame | None = None


def check_save_path(path: Path) -> None:
    """``--save`` must name a writable ``.rrd`` file (checked before anything is read)."""
    if Path(path).suffix != ".rrd":
        raise InputError("--save: expected a file name ending in .rrd", path)
    check_output_file(path, "--save")


def record_scene(scene: Scene, *, save: Path | None = None, spawn: bool = False,
                 progress: bool = True) -> RecordStats:
    """Record a scene to ``save`` (atomically: a temporary file renamed when complete)
    and/or a spawned viewer.

    Raises:
        InputError: an unwritable ``save``; no viewer to spawn.
    """
    from tqdm import tqdm

    start = time.perf_counter()
    rec = rr.RecordingStream("flowmot")  # a fresh recording id: two files open side by side
    partial = None
    if save is not None:
        check_save_path(save)
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        partial = Path(save).with_name(f".{Path(save).name}.partial-{os.getpid()}")
    _connect(rec, partial, spawn)
    try:
        logger = FrameLogger(rec, scene.options.colour, scene.options.trail)
        logger.log_camera(scene.reader.calib)
        if scene.reader.poses_world_lidar is not None:
            logger.log_ego_path(scene.reader.poses_world_lidar)
        frame = None
        for frame in tqdm(scene_frames(scene), total=len(scene.frames), desc="view",
                          unit="frame", disable=not progress):
            logger.log_frame(frame)
        _finish(rec)
    except BaseException:
        if partial is not None:
            partial.unlink(missing_ok=True)
        raise
    size = 0
    if partial is not None:
        partial.replace(save)
        size = Path(save).stat().st_size
    return RecordStats(len(scene.frames), time.perf_counter() - start, size, frame)


def _connect(rec: rr.RecordingStream, file: Path | None, spawn: bool) -> None:
    """Send the stream to ``file``, a spawned viewer, or both."""
    if not spawn:
        if file is not None:
            rec.save(file, default_blueprint=blueprint())
        return
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--spawn: no display to open the Rerun viewer on (DISPLAY is not "
                         "set); pass --save FILE.rrd and open the file where there is one")
    try:
        rec.spawn(connect=False)
    except Exception as error:  # no viewer binary
        raise InputError(f"--spawn: could not start the Rerun viewer ({error}); pass "
                         "--save FILE.rrd and open it with `rerun FILE.rrd`") from None
    sinks = [rr.GrpcSink()] + ([rr.FileSink(str(file))] if file is not None else [])
    rec.set_sinks(*sinks)
    rec.send_blueprint(blueprint())


def live_recording(frames: Iterable[ViewFrame], *, save: Path | None = None,
                   spawn: bool = True, colour: str = "height") -> None:
    """Stream frames as they come (the live env) to a spawned viewer and/or a file."""
    rec = rr.RecordingStream("flowmot-live")
    if save is not None:
        check_save_path(save)
    _connect(rec, save, spawn)
    logger = FrameLogger(rec, colour, ViewOptions().trail)
    for frame in frames:
        logger.log_frame(frame)
    _finish(rec)


def _finish(rec: rr.RecordingStream) -> None:
    """Flush every sink; a viewer that never answered is a one-line error."""
    try:
        rec.flush()
    except RuntimeError as error:
        raise InputError(f"the Rerun viewer did not answer ({error}); pass --save FILE.rrd "
                         "instead") from None
    rec.disconnect()
