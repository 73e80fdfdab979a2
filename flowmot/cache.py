"""On-disk cache of scene-flow estimates (docs/architecture.md "Python seams").

Scene flow is the expensive step (~0.5 s a pair on CPU), so ``track``,
``sweep`` and ``demo`` keep each estimate on disk and a second tracker,
threshold or frame-rate run over the same pairs costs nothing. An entry is
keyed by the estimator's ``cache_key`` (which names the checkpoint's content
hash and sampling settings for FlowNet3D), the sequence and the frame pair, so
5 Hz pairs (t, t+2) are entries of their own. Layout::

    <cache>/<cache_key>/<sequence>/<frame_a>_<frame_b>.npz   (flow float32, digest)

An entry is the flow of every point of frame a's cloud, never of a query's rows only:
later runs read other rows (other tracklets, ``flowmot view``'s arrows), so a run that
keeps a cache asks for the whole cloud (docs/architecture.md, "Python seams").

Each entry also stores a digest of the two point clouds it was computed from:
if preprocessing changed (another field-of-view margin, ground threshold,
...), the entry no longer matches and is recomputed rather than reused
silently. Entries are written to a temporary file and renamed, so a stopped
run never leaves a half-written entry; an unreadable entry counts as a miss, and
so does one holding NaN or inf flow (every estimator answers finite flow, so such
an entry is corrupt): a FlowMOTWarning names its file, and the recomputed flow
replaces it.
"""

from __future__ import annotations

import hashlib
import re
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowmot.errors import FlowMOTWarning, InputError
from flowmot.io import atomic_open


def cloud_digest(pc1: np.ndarray, pc2: np.ndarray) -> str:
    """SHA-1 of the two clouds' float32 xyz bytes (and shapes)."""
    sha = hashlib.sha1()
    for cloud in (pc1, pc2):
        xyz = np.ascontiguousarray(np.asarray(cloud)[:, :3], dtype=np.float32)
        sha.update(str(xyz.shape).encode())
        sha.update(xyz.tobytes())
    return sha.hexdigest()


def _safe_name(key: str) -> str:
    """A file-system-safe folder name for a cache key (long keys get a hash suffix)."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", key).strip("._") or "estimator"
    if len(name) > 100 or name != key:
        name = f"{name[:80]}-{hashlib.sha1(key.encode()).hexdigest()[:10]}"
    return name


@dataclass
class CacheStats:
    """Counts and seconds over a cache's life."""

    hits: int = 0
    misses: int = 0
    compute_s: float = 0.0  # time spent in the estimator on misses


class FlowCache:
    """Scene-flow cache under ``root`` (``None``: no caching, always compute).

    Args:
        root: cache folder (created on first write).
    """

    def __init__(self, root: str | Path | None) -> None:
        self.root = None if root is None else Path(root)
        self.stats = CacheStats()
        self.writable = self.root is not None  # False after a failed write: read-only cache

    def path(self, cache_key: str, sequence: str, frame_a: int, frame_b: int) -> Path:
        """Where the entry of one pair lives."""
        if self.root is None:
            raise ValueError("caching is disabled (root is None)")
        return self.root / _safe_name(cache_key) / sequence / f"{frame_a:06d}_{frame_b:06d}.npz"

    def load(
        self, cache_key: str, sequence: str, frame_a: int, frame_b: int, digest: str, n_points: int
    ) -> np.ndarray | None:
        """The cached flow, or None when missing, stale (other clouds) or unreadable."""
        if self.root is None:
            return None
        path = self.path(cache_key, sequence, frame_a, frame_b)
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["digest"]) != digest:
                    return None
                flow = np.asarray(data["flow"], dtype=np.float32)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
            return None
        if flow.shape != (n_points, 3):
            return None
        if not np.isfinite(flow).all():
            bad = int((~np.isfinite(flow).all(axis=1)).sum())
            warnings.warn(f"scene-flow cache entry {path} holds NaN/inf flow for {bad} of "
                          f"{len(flow)} points; recomputing it", FlowMOTWarning, stacklevel=3)
            return None
        return flow

    def store(
        self, cache_key: str, sequence: str, frame_a: int, frame_b: int, digest: str,
        flow: np.ndarray,
    ) -> None:
        """Write an entry atomically (temporary file in the same folder, then rename).

        A cache that cannot be written (read-only, not permitted, full) is not
        an error: one FlowMOTWarning names it, and the run goes on without
        storing (entries already there are still read).
        """
        if self.root is None or not self.writable:
            return
        path = self.path(cache_key, sequence, frame_a, frame_b)
        try:
            with atomic_open(path, "wb") as stream:
                np.savez(stream, flow=np.asarray(flow, dtype=np.float32), digest=np.str_(digest))
        except InputError as error:
            self.writable = False
            warnings.warn(f"scene-flow cache {self.root} is not writable ({error.reason}); "
                          "continuing without storing flow", FlowMOTWarning, stacklevel=2)

    def flow(
        self, estimator, sequence: str, frame_a: int, frame_b: int,
        pc1: np.ndarray, pc2: np.ndarray,
    ) -> np.ndarray:
        """Flow of ``pc1`` (frame a) into frame b: from the cache, else estimated and stored.

        Estimators with ``cacheable = False`` (the per-pair oracle) are always
        run and never stored.
        """
        cacheable = self.root is not None and getattr(estimator, "cacheable", True)
        digest = cloud_digest(pc1, pc2) if cacheable else ""
        if cacheable:
            cached = self.load(estimator.cache_key, sequence, frame_a, frame_b, digest, len(pc1))
            if cached is not None:
                self.stats.hits += 1
                return cached
        start = time.perf_counter()
        flow = np.asarray(estimator.estimate(pc1, pc2), dtype=np.float32)
        self.stats.compute_s += time.perf_counter() - start
        self.stats.misses += 1
        if cacheable:
            self.store(estimator.cache_key, sequence, frame_a, frame_b, digest, flow)
        return flow
