"""Label-free checks of a scene-flow estimator on real scans (``flowmot eval-flow`` on a
KITTI raw drive, which has no flow truth).

* **Static-point agreement.** The reference is the ego-motion flow ``T p - p`` of every
  point, with ``T`` from registering the two *full* scans (360 degrees, ground included,
  6 degrees of freedom), which the estimator never
  sees: it gets FlowMOT's inputs, the non-ground points of the expanded field of view
  (:func:`flowmot.preprocess.flow_input_points`). Over those points: median and mean of
  ``|pred - ego flow|`` and the shares within 0.1 m and 0.3 m. The drive's pairs are
  registered in order as odometry (:class:`flowmot.flow.odometry.Odometry`: each from the
  previous pair's motion; the first, and any after a gap or a jump, per pair). Moving
  objects count as disagreement, so no estimator scores 100 %; most points of a street are static.
* **Identity test.** A scan against itself: the mean ``|flow|`` (should be ~0); and one
  random half of the scan against the other half (``identity_resampled_mean``).

Scans that cannot stand for a sweep are left out before anything is scored, each with a
warning naming the file (:func:`screen_drive`): a scan of fewer than
:data:`MIN_SCAN_POINTS` points, and a scan holding the same bytes as the one before it (a
stuck sensor or a copying slip: a "pair" with no motion in it). A drive left without one
usable consecutive pair is refused (``InputError``), never scored as NaN.
"""

from __future__ import annotations

import hashlib
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from flowmot.errors import FlowMOTWarning, InputError
from flowmot.flow.base import Estimator
from flowmot.flow.odometry import Odometry, ego_pose
from flowmot.kitti.raw import RawDrive
from flowmot.kitti.velodyne import POINT_BYTES

#: Agreement thresholds [m] reported as ``within_<t>``.
THRESHOLDS = (0.1, 0.3)
#: A raw scan with fewer points is not a LiDAR sweep (an HDL-64E scan holds ~120 k points;
#: the KITTI raw sample's fewest is ~110 k): it is left out of the checks.
MIN_SCAN_POINTS = 1000


@dataclass
class DriveScreen:
    """The scans of a raw drive that the checks may use (:func:`screen_drive`).

    Attributes:
        pairs: index pairs ``(i, i + 1)`` of consecutive frame ids, both scans usable and
            not the same bytes.
        scans: indices of usable scans (candidates for the identity test).
        skipped: ``{"file", "reason"}`` of every scan left out.
    """

    pairs: list[tuple[int, int]]
    scans: list[int]
    skipped: list[dict] = field(default_factory=list)


def screen_drive(drive: RawDrive, warn: bool = True) -> DriveScreen:
    """Which scans and pairs of ``drive`` the checks use; a warning names each one left out.

    Left out: scans of fewer than :data:`MIN_SCAN_POINTS` points (counted from the file
    size, 16 bytes a point) and a scan with the same bytes as the previous frame's
    (together with that pair).

    Raises:
        InputError: no usable pair of consecutive scans is left (one scan, only tiny or
            repeated ones, or only gaps).
    """
    usable, repeated, skipped = [], set(), []
    previous_digest = None
    for i in range(len(drive)):
        path = drive.scan_path(i)
        points = path.stat().st_size // POINT_BYTES
        digest = hashlib.sha1(path.read_bytes()).digest()
        if points < MIN_SCAN_POINTS:
            skipped.append({"file": str(path), "reason": f"holds {points} points (fewer than "
                            f"{MIN_SCAN_POINTS}: not a LiDAR sweep)"})
        elif digest == previous_digest:
            repeated.add(i)
            skipped.append({"file": str(path), "reason": "holds the same scan as the previous "
                            "frame (no motion can be measured)"})
        else:
            usable.append(i)
        previous_digest = digest
    ok = set(usable)
    pairs = [(i, j) for i, j in drive.consecutive_pairs() if i in ok and j in ok]
    if warn:
        for item in skipped:
            warnings.warn(f"{item['file']}: {item['reason']}; left out of eval-flow",
                          FlowMOTWarning, stacklevel=2)
    if not pairs:
        raise InputError(f"no usable pair of consecutive scans among {len(drive)} (eval-flow "
                         f"needs two consecutive frames of >= {MIN_SCAN_POINTS} points each, "
                         f"not the same scan; {len(skipped)} left out)", drive.path)
    return DriveScreen(pairs, usable, skipped)


def reference_pose(scan1: np.ndarray, scan2: np.ndarray,
                   odometry: Odometry | None = None) -> tuple[np.ndarray, bool]:
    """Ego pose between two full scans (6-DoF registration, ground included) and whether
    it was found: by ``odometry`` over a drive's consecutive pairs (the pairs in order:
    constant-velocity starts), per pair without one (:func:`flowmot.flow.odometry.ego_pose`)."""
    if odometry is None:
        return ego_pose(scan1[:, :3], scan2[:, :3], planar=False)
    return odometry.register(scan1[:, :3], scan2[:, :3])


def identity_flow(estimator: Estimator, cloud: np.ndarray) -> float:
    """Mean ``|flow|`` [m] of ``cloud`` against itself."""
    flow = estimator.estimate(cloud, cloud.copy())
    return float(np.linalg.norm(flow, axis=1).mean()) if len(flow) else 0.0


def identity_resampled_flow(estimator: Estimator, cloud: np.ndarray, seed: int = 0) -> float:
    """Mean ``|flow|`` [m] of one random half of ``cloud`` against the other half: the same
    scene, no shared point (true flow 0). Unlike :func:`identity_flow`, no estimator can
    pass it by noticing that its two inputs are the same array."""
    perm = np.random.default_rng(seed).permutation(len(cloud))
    half = len(cloud) // 2
    flow = estimator.estimate(cloud[perm[:half]], cloud[perm[half:]])
    return float(np.linalg.norm(flow, axis=1).mean()) if len(flow) else 0.0


def evaluate_label_free(estimator: Estimator, drive: RawDrive, max_pairs: int = 0,
                        identity_scans: int = 3, progress: bool = True,
                        memo: dict | None = None) -> dict:
    """Static-point agreement over the drive's consecutive pairs, plus the identity test.

    Only the scans and pairs :func:`screen_drive` keeps are used (``skipped_scans`` lists
    the others). Returns a JSON-ready dict: ``estimator``, ``cache_key``, ``pairs``, ``points``,
    ``median``, ``mean``, ``within_0.1``, ``within_0.3`` (fractions), ``identity_mean``
    and ``identity_resampled_mean`` (mean |flow| over ``identity_scans`` scans spread over
    the drive), ``per_pair``
    (median and share within 0.1 m of each pair, with its frame ids and ego step),
    ``registration_failed`` (pairs whose reference did not converge; skipped) and
    ``seconds_per_pair`` (the estimator only).

    ``memo``: a dict kept between calls on the same drive (reference poses and FlowMOT's
    input clouds), so scoring several estimators registers each pair once.
    """
    from flowmot.preprocess import flow_input_points

    memo = {} if memo is None else memo
    if "screen" not in memo:
        memo["screen"] = screen_drive(drive)
    screen = memo["screen"]
    pairs = screen.pairs
    if max_pairs > 0:
        pairs = pairs[:max_pairs]
    errors, per_pair, failed = [], [], []
    seconds = 0.0
    inputs = memo.setdefault("inputs", {})
    poses = memo.setdefault("poses", {})
    odometry = Odometry(planar=False)

    def cloud(i: int) -> np.ndarray:
        if i not in inputs:
            inputs[i] = flow_input_points(drive.points(i)).astype(np.float32)
        return inputs[i]

    for i, j in tqdm(pairs, desc=f"eval-flow {estimator.cache_key}", disable=not progress,
                     leave=False):
        if (i, j) not in poses:
            poses[i, j] = reference_pose(drive.points(i), drive.points(j), odometry)
        pose, ok = poses[i, j]
        if not ok:
            failed.append(drive.frame_ids[i])
            continue
        pc1, pc2 = cloud(i), cloud(j)
        t0 = time.perf_counter()
        pred = estimator.estimate(pc1, pc2)
        seconds += time.perf_counter() - t0
        ego = pc1 @ pose[:3, :3].T.astype(np.float32) + pose[:3, 3].astype(np.float32) - pc1
        err = np.linalg.norm(pred - ego, axis=1)
        errors.append(err)
        per_pair.append({"frames": [drive.frame_ids[i], drive.frame_ids[j]],
                         "ego_step": float(np.linalg.norm(pose[:3, 3])),
                         "median": float(np.median(err)), "within_0.1": float((err < 0.1).mean())})
    err = np.concatenate(errors) if errors else np.zeros(0)
    spread = np.linspace(0, len(screen.scans) - 1, max(1, identity_scans)).astype(int)
    picks = [screen.scans[k] for k in np.unique(spread)]
    identity = [identity_flow(estimator, cloud(int(k))) for k in picks]
    resampled = [identity_resampled_flow(estimator, cloud(int(k))) for k in picks]
    out = {"estimator": estimator.cache_key.split("-")[0], "cache_key": estimator.cache_key,
           "data": str(drive.path), "pairs": len(errors), "points": int(len(err)),
           "median": float(np.median(err)) if len(err) else float("nan"),
           "mean": float(err.mean()) if len(err) else float("nan")}
    for t in THRESHOLDS:
        out[f"within_{t:g}"] = float((err < t).mean()) if len(err) else float("nan")
    out.update({"identity_mean": float(np.mean(identity)),
                "identity_resampled_mean": float(np.mean(resampled)), "identity_scans": len(picks),
                "registration_failed": failed, "skipped_scans": screen.skipped,
                "per_pair": per_pair,
                "seconds_per_pair": seconds / max(1, len(errors))})
    return out


def format_label_free(results: list[dict]) -> str:
    """Human-readable table of :func:`evaluate_label_free` results."""
    head = (f"{'estimator':<12}{'pairs':>6}{'points':>10}{'median[m]':>11}{'mean[m]':>9}"
            f"{'<0.1m%':>8}{'<0.3m%':>8}{'identity[m]':>13}{'halves[m]':>11}")
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(f"{r['estimator']:<12}{r['pairs']:>6}{r['points']:>10}{r['median']:>11.4f}"
                     f"{r['mean']:>9.4f}{100 * r['within_0.1']:>8.2f}{100 * r['within_0.3']:>8.2f}"
                     f"{r['identity_mean']:>13.4f}{r['identity_resampled_mean']:>11.4f}")
    return "\n".join(lines)
