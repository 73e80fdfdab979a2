"""Plain records the metric core works on, and their flattening into one set of arrays.

A dataset adapter (``kitti_adapter``) reads files, applies the class and ignore
rules and hands the core one :class:`SequenceData` per sequence: per frame the
ground-truth ids, the tracker ids and scores, the similarity matrix (3D or 2D
IoU) and two ignore masks. The core never sees a file, a box or a class name
(TrackEval's shape).

:func:`flatten` turns those records into :class:`FlatData`: every box of every
frame in one array, a global id per ground-truth trajectory and per tracker
track, and the sparse list of ground-truth/tracker pairs with positive
similarity. The similarity matrices are therefore computed once (by the
adapter) and reused for every score threshold of the recall sweep.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowmot.errors import InputError


@dataclass
class FrameData:
    """One frame of one sequence, for one evaluated category.

    Attributes:
        gt_ids: ``(G,)`` int ground-truth track ids (unique within the sequence).
        gt_ignored: ``(G,)`` bool; an ignored box is neither a TP nor an FN
            (truncated, unknown occlusion, neighbouring class such as Van for Car).
        tracker_ids: ``(T,)`` int tracker track ids (unique within the frame).
        tracker_scores: ``(T,)`` float per-row confidence.
        tracker_ignorable: ``(T,)`` bool; a box that, when left unmatched, is not
            an FP (neighbouring class, 2D height <= 25 px, inside a DontCare region).
        similarity: ``(G, T)`` float IoU in [0, 1] between every pair.
    """

    gt_ids: np.ndarray
    gt_ignored: np.ndarray
    tracker_ids: np.ndarray
    tracker_scores: np.ndarray
    tracker_ignorable: np.ndarray
    similarity: np.ndarray

    def __post_init__(self) -> None:
        self.gt_ids = np.asarray(self.gt_ids, dtype=np.int64).reshape(-1)
        self.gt_ignored = np.asarray(self.gt_ignored, dtype=bool).reshape(-1)
        self.tracker_ids = np.asarray(self.tracker_ids, dtype=np.int64).reshape(-1)
        self.tracker_scores = np.asarray(self.tracker_scores, dtype=np.float64).reshape(-1)
        self.tracker_ignorable = np.asarray(self.tracker_ignorable, dtype=bool).reshape(-1)
        g, t = len(self.gt_ids), len(self.tracker_ids)
        self.similarity = np.asarray(self.similarity, dtype=np.float64).reshape(g, t)
        if len(self.gt_ignored) != g:
            raise ValueError("gt_ignored must have one entry per ground-truth box")
        if len(self.tracker_scores) != t or len(self.tracker_ignorable) != t:
            raise ValueError("tracker_scores/tracker_ignorable must have one entry per tracker box")

    @classmethod
    def empty(cls) -> FrameData:
        """A frame with no boxes at all."""
        return cls(
            np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0, np.int64),
            np.zeros(0), np.zeros(0, bool), np.zeros((0, 0)),
        )


@dataclass
class SequenceData:
    """The evaluated frames of one sequence (in time order)."""

    name: str
    frames: list[FrameData]
    frame_ids: list[int] = field(default_factory=list)


@dataclass
class FlatData:
    """Every box of every frame of every sequence, flattened (see module doc).

    Ground-truth arrays are indexed by box (in frame order), tracker arrays by
    box, ``edge_*`` by ground-truth/tracker pair with positive similarity.
    ``gt_traj``/``trk_track`` are global ids: contiguous, and disjoint between
    sequences.
    """

    n_frames: int
    gt_frame: np.ndarray
    gt_traj: np.ndarray
    gt_ignored: np.ndarray
    trk_frame: np.ndarray
    trk_track: np.ndarray
    trk_ignorable: np.ndarray
    trk_score: np.ndarray  # (n_trk_boxes,) each row's score as given
    track_score: np.ndarray  # (n_tracks,) each track's mean score, computed once
    edge_gt: np.ndarray
    edge_trk: np.ndarray
    edge_sim: np.ndarray
    gt_offsets: np.ndarray  # (n_frames + 1,): frame f's gt boxes are [off[f], off[f+1])
    trk_offsets: np.ndarray
    seq_of_traj: np.ndarray  # (n_traj,) sequence index of each global trajectory
    seq_of_track: np.ndarray
    frames: list[FrameData]

    @property
    def n_gt(self) -> int:
        """Number of ground-truth boxes that count (not ignored)."""
        return int(np.count_nonzero(~self.gt_ignored))

    @property
    def n_traj(self) -> int:
        return len(self.seq_of_traj)

    @property
    def n_tracks(self) -> int:
        return len(self.track_score)

    @property
    def n_trk_boxes(self) -> int:
        return len(self.trk_track)


def _global_ids(ids_per_frame: list[np.ndarray], offset: int) -> tuple[list[np.ndarray], int]:
    """Map a sequence's ids to contiguous integers starting at ``offset``."""
    if not ids_per_frame:
        return [], 0
    all_ids = np.concatenate(ids_per_frame)
    unique, inverse = np.unique(all_ids, return_inverse=True)
    mapped, start = [], 0
    for ids in ids_per_frame:
        mapped.append(inverse[start:start + len(ids)] + offset)
        start += len(ids)
    return mapped, len(unique)


def _track_means(track: np.ndarray, scores: np.ndarray, n_track: int) -> np.ndarray:
    """Mean score per track, as ``first + mean(score - first)``.

    The offset form makes a constant-score track's mean equal its score
    exactly (a plain sum of 20 times 0.3 divided by 20 is 0.29999999999999993).
    """
    if n_track == 0:
        return np.zeros(0)
    first = np.zeros(n_track)
    first[track[::-1]] = scores[::-1]  # the first row's score of each track
    delta = scores - first[track]
    counts = np.maximum(np.bincount(track, minlength=n_track), 1)
    return first + np.bincount(track, weights=delta, minlength=n_track) / counts


def flatten(sequences: list[SequenceData]) -> FlatData:
    """Concatenate per-frame records into :class:`FlatData`.

    ``track_score`` is each tracker track's mean score within its sequence,
    computed once (the ``once`` score average); the rows' own scores stay in
    ``trk_score`` for the script's pass-by-pass re-averaging
    (:mod:`flowmot.evaluate.script_scores`, docs/evaluation.md).

    Raises:
        InputError: a tracker id appears twice in one frame.
    """
    frames: list[FrameData] = []
    gt_traj, trk_track, seq_traj, seq_track = [], [], [], []
    n_traj = n_track = 0
    for s, seq in enumerate(sequences):
        for f, frame in zip(seq.frame_ids or range(len(seq.frames)), seq.frames, strict=True):
            if len(np.unique(frame.tracker_ids)) != len(frame.tracker_ids):
                ids, counts = np.unique(frame.tracker_ids, return_counts=True)
                raise InputError(
                    f"sequence {seq.name}, frame {f}: tracker id {int(ids[counts > 1][0])} "
                    "appears more than once"
                )
        g_ids, n_g = _global_ids([fr.gt_ids for fr in seq.frames], n_traj)
        t_ids, n_t = _global_ids([fr.tracker_ids for fr in seq.frames], n_track)
        gt_traj += g_ids
        trk_track += t_ids
        seq_traj.append(np.full(n_g, s))
        seq_track.append(np.full(n_t, s))
        n_traj += n_g
        n_track += n_t
        frames += seq.frames

    def cat(parts: list[np.ndarray], dtype) -> np.ndarray:
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    n_frames = len(frames)
    gt_counts = np.array([len(fr.gt_ids) for fr in frames], dtype=np.int64)
    trk_counts = np.array([len(fr.tracker_ids) for fr in frames], dtype=np.int64)
    gt_offsets = np.concatenate([[0], np.cumsum(gt_counts)]).astype(np.int64)
    trk_offsets = np.concatenate([[0], np.cumsum(trk_counts)]).astype(np.int64)
    trk_track_arr = cat(trk_track, np.int64)
    scores = cat([fr.tracker_scores for fr in frames], np.float64)
    track_score = _track_means(trk_track_arr, scores, n_track)

    e_gt, e_trk, e_sim = [], [], []
    for f, frame in enumerate(frames):
        rows, cols = np.nonzero(frame.similarity > 0.0)
        if len(rows):
            e_gt.append(rows + gt_offsets[f])
            e_trk.append(cols + trk_offsets[f])
            e_sim.append(frame.similarity[rows, cols])
    return FlatData(
        n_frames=n_frames,
        gt_frame=np.repeat(np.arange(n_frames), gt_counts),
        gt_traj=cat(gt_traj, np.int64),
        gt_ignored=cat([fr.gt_ignored for fr in frames], bool),
        trk_frame=np.repeat(np.arange(n_frames), trk_counts),
        trk_track=trk_track_arr,
        trk_ignorable=cat([fr.tracker_ignorable for fr in frames], bool),
        trk_score=scores,
        track_score=track_score,
        edge_gt=cat(e_gt, np.int64),
        edge_trk=cat(e_trk, np.int64),
        edge_sim=np.minimum(cat(e_sim, np.float64), 1.0),
        gt_offsets=gt_offsets,
        trk_offsets=trk_offsets,
        seq_of_traj=cat(seq_traj, np.int64),
        seq_of_track=cat(seq_track, np.int64),
        frames=frames,
    )
