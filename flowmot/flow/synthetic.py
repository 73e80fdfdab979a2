"""A small stand-alone generator of rigid-motion scene-flow pairs in the project's layout.

It exists so that ``flowmot.flow`` can be tested and trained before (or without) the
highway-env simulator: a flat ground plane, static structures (walls, buildings, poles) and
moving boxes (cars, trucks, some parked) with constant speed and yaw rate, seen by a
LiDAR-like sensor (elevation beams x azimuth steps, ray-cast analytically against boxes and
the plane, range noise) mounted on an ego vehicle that also moves. Flow follows the
architecture doc: ``pos1 + flow`` is the same surface point at t+1 in the LiDAR frame of
t+1 (ego motion included). Files: ``<root>/scene_flow/SSSS/FFFFFF.npz`` and
``<root>/splits/{train,val}.txt``.

Run: ``python -m flowmot.flow.synthetic --out ROOT --sequences 8 --frames 11 --seed 0``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowmot.boxes import rotation_z
from flowmot.io import atomic_open
from flowmot.kitti.layout import split_path
from flowmot.kitti.splits import write_split_file


@dataclass(frozen=True)
class SyntheticConfig:
    """Scene and sensor parameters (units in brackets)."""

    n_beams: int = 64  # elevation channels
    elevation_deg: tuple[float, float] = (-24.8, 2.0)  # [deg] lowest, highest beam
    azimuth_steps: int = 2048  # per full 360 deg turn
    azimuth_half_deg: float = 180.0  # [deg] only rays with |azimuth| below this are cast
    max_range: float = 70.0  # [m]
    range_noise: float = 0.02  # [m] std of Gaussian range noise
    sensor_height: float = 1.73  # [m] above the ground plane
    hz: float = 10.0  # [Hz] frame rate
    n_movers: tuple[int, int] = (4, 12)  # boxes with their own motion (inclusive range)
    parked_fraction: float = 0.2  # movers that stand still
    mover_speed: tuple[float, float] = (2.0, 30.0)  # [m/s]
    yaw_rate: float = 0.1  # [rad/s] max |yaw rate| of movers and ego
    ego_lane_half_width: float = 3.5  # [m] movers start outside |y| < this (no collisions)
    ego_speed: tuple[float, float] = (0.0, 25.0)  # [m/s]
    n_static: tuple[int, int] = (6, 16)  # walls, buildings, poles


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation_z(yaw)
    t[:3, 3] = (x, y, z)
    return t


def _ray_box(origin: np.ndarray, dirs: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Hit distance of rays (R,3 unit) from ``origin`` against an oriented box; inf if none."""
    rot_t = rotation_z(box[6]).T
    o = rot_t @ (origin - box[:3])
    d = dirs @ rot_t.T
    half = box[3:6] / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_near <= t_far) & (t_near > 0.0)
    return np.where(hit, t_near, np.inf)


class _Scene:
    """Actors (world-frame boxes with velocities) and the ego trajectory of one sequence."""

    def __init__(self, cfg: SyntheticConfig, rng: np.random.Generator):
        self.cfg = cfg
        movers, vel = [], []
        for _ in range(rng.integers(cfg.n_movers[0], cfg.n_movers[1] + 1)):
            truck = rng.random() < 0.2
            l, w, h = (rng.uniform(7, 12), rng.uniform(2.3, 2.6), rng.uniform(2.8, 3.8)) if truck \
                else (rng.uniform(3.6, 5.0), rng.uniform(1.6, 2.0), rng.uniform(1.4, 1.8))
            x = rng.uniform(-5, 60)
            y = rng.choice([-1, 1]) * rng.uniform(cfg.ego_lane_half_width + w / 2, 11)
            heading = (0.0 if rng.random() < 0.7 else np.pi) + rng.normal(0, 0.05)
            speed = 0.0 if rng.random() < cfg.parked_fraction else rng.uniform(*cfg.mover_speed)
            movers.append([x, y, h / 2, l, w, h, heading])
            vel.append([speed, rng.uniform(-cfg.yaw_rate, cfg.yaw_rate) * (speed > 0)])
        self.movers = np.array(movers, dtype=np.float64).reshape(-1, 7)
        self.mover_vel = np.array(vel, dtype=np.float64).reshape(-1, 2)
        statics = []
        for _ in range(rng.integers(cfg.n_static[0], cfg.n_static[1] + 1)):
            kind = rng.integers(3)
            side = rng.choice([-1, 1])
            x = rng.uniform(-10, 80)
            if kind == 0:  # building
                l, w, h = rng.uniform(6, 25), rng.uniform(4, 12), rng.uniform(3, 10)
                y = side * rng.uniform(15, 25)
            elif kind == 1:  # wall / barrier
                l, w, h = rng.uniform(10, 40), 0.4, rng.uniform(0.8, 2.5)
                y = side * rng.uniform(12.5, 14)
            else:  # pole
                l, w, h = 0.3, 0.3, rng.uniform(3, 8)
                y = side * rng.uniform(12, 15)
            statics.append([x, y, h / 2, l, w, h, rng.normal(0, 0.05)])
        self.statics = np.array(statics, dtype=np.float64).reshape(-1, 7)
        self.ego_speed = rng.uniform(*cfg.ego_speed)
        self.ego_yaw_rate = rng.uniform(-cfg.yaw_rate, cfg.yaw_rate) / 2.0

    @staticmethod
    def _advance(x, y, yaw, speed, yaw_rate, t):
        if abs(yaw_rate) < 1e-9:
            return x + speed * t * np.cos(yaw), y + speed * t * np.sin(yaw), yaw
        r = speed / yaw_rate
        yaw_t = yaw + yaw_rate * t
        return x + r * (np.sin(yaw_t) - np.sin(yaw)), y - r * (np.cos(yaw_t) - np.cos(yaw)), yaw_t

    def boxes_world(self, t: float) -> np.ndarray:
        out = self.movers.copy()
        for i, (speed, rate) in enumerate(self.mover_vel):
            out[i, 0], out[i, 1], out[i, 6] = self._advance(
                *self.movers[i, [0, 1, 6]], speed, rate, t)
        return out

    def ego_pose(self, t: float) -> np.ndarray:
        x, y, yaw = self._advance(0.0, 0.0, 0.0, self.ego_speed, self.ego_yaw_rate, t)
        return _pose(x, y, self.cfg.sensor_height, yaw)


def _scan(scene: _Scene, t: float, rng: np.random.Generator):
    """Ray-cast one scan at time t: points (lidar frame), hit actor (-1 static/ground), ground."""
    cfg = scene.cfg
    elev = np.deg2rad(np.linspace(cfg.elevation_deg[0], cfg.elevation_deg[1], cfg.n_beams))
    az = np.arange(cfg.azimuth_steps) * (2 * np.pi / cfg.azimuth_steps) - np.pi
    az = az[np.abs(az) < np.deg2rad(cfg.azimuth_half_deg)]
    az = az + rng.uniform(0, 2 * np.pi / cfg.azimuth_steps)  # scan phase differs per frame
    ee, aa = np.meshgrid(elev, az, indexing="ij")
    dirs_lidar = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], -1)
    dirs_lidar = dirs_lidar.reshape(-1, 3)
    pose = scene.ego_pose(t)
    origin, dirs = pose[:3, 3], dirs_lidar @ pose[:3, :3].T
    movers = scene.boxes_world(t)
    boxes = np.concatenate([movers, scene.statics])
    best = np.full(len(dirs), np.inf)
    owner = np.full(len(dirs), -2, dtype=np.int64)  # -2 ground / none, -1 static, >=0 mover
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
    best = np.minimum(best, t_ground)
    for i, box in enumerate(boxes):
        t_hit = _ray_box(origin, dirs, box)
        closer = t_hit < best
        best[closer] = t_hit[closer]
        owner[closer] = i if i < len(movers) else -1
    keep = best < cfg.max_range
    rng_noise = rng.normal(0.0, cfg.range_noise, keep.sum())
    pts_lidar = dirs_lidar[keep] * (best[keep] + rng_noise)[:, None]
    owner = owner[keep]
    return pts_lidar.astype(np.float32), owner, owner == -2, movers


def _flow(scene: _Scene, pts_lidar: np.ndarray, owner: np.ndarray, t0: float, t1: float):
    """Scene flow of scan-t0 points into the LiDAR frame of t1."""
    pose0, pose1 = scene.ego_pose(t0), scene.ego_pose(t1)
    p_world = pts_lidar.astype(np.float64) @ pose0[:3, :3].T + pose0[:3, 3]
    b0, b1 = scene.boxes_world(t0), scene.boxes_world(t1)
    q_world = p_world.copy()
    for i in np.unique(owner[owner >= 0]):
        sel = owner == i
        m0, m1 = _pose(*b0[i, :3], b0[i, 6]), _pose(*b1[i, :3], b1[i, 6])
        motion = m1 @ np.linalg.inv(m0)
        q_world[sel] = p_world[sel] @ motion[:3, :3].T + motion[:3, 3]
    inv1 = np.linalg.inv(pose1)
    q_lidar1 = q_world @ inv1[:3, :3].T + inv1[:3, 3]
    return (q_lidar1 - pts_lidar).astype(np.float32)


def generate_sequence(cfg: SyntheticConfig, n_frames: int, seed: int) -> list[dict]:
    """Pairs (frame k -> k+1) of one synthetic sequence as dicts of the npz arrays."""
    rng = np.random.default_rng(seed)
    scene = _Scene(cfg, rng)
    dt = 1.0 / cfg.hz
    scans = [_scan(scene, k * dt, rng) for k in range(n_frames)]
    pairs = []
    for k in range(n_frames - 1):
        p1, own1, g1, _ = scans[k]
        p2, own2, g2, _ = scans[k + 1]
        pairs.append({
            "pos1": p1, "pos2": p2, "flow": _flow(scene, p1, own1, k * dt, (k + 1) * dt),
            "instance1": np.where(own1 >= 0, own1, -1).astype(np.int32),
            "instance2": np.where(own2 >= 0, own2, -1).astype(np.int32),
            "ground1": g1, "ground2": g2,
        })
    return pairs


def write_dataset(root: str | Path, n_sequences: int, n_frames: int, seed: int = 0,
                  val_fraction: float = 0.25, cfg: SyntheticConfig | None = None) -> list[Path]:
    """Write ``n_sequences`` sequences of ``n_frames`` frames; returns the pair files written.

    The last ``round(val_fraction * n_sequences)`` sequences (at least one when
    ``n_sequences > 1`` and ``val_fraction > 0``) form the val split.
    """
    cfg = cfg or SyntheticConfig()
    root = Path(root)
    n_val = int(round(val_fraction * n_sequences))
    if n_sequences > 1 and val_fraction > 0:
        n_val = max(1, n_val)
    seqs = [f"{i:04d}" for i in range(n_sequences)]
    written = []
    for i, seq in enumerate(seqs):
        out_dir = root / "scene_flow" / seq
        for k, pair in enumerate(generate_sequence(cfg, n_frames, seed * 100003 + i)):
            path = out_dir / f"{k:06d}.npz"
            with atomic_open(path, "wb") as handle:
                np.savez_compressed(handle, **pair)
            written.append(path)
    split = {"train": seqs[: n_sequences - n_val], "val": seqs[n_sequences - n_val:]}
    for name, ids in split.items():
        write_split_file(split_path(root, name), ids)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--sequences", type=int, default=8)
    ap.add_argument("--frames", type=int, default=11)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val-fraction", type=float, default=0.25)
    ap.add_argument("--azimuth-half-deg", type=float, default=180.0,
                    help="cast only rays within this azimuth of +x (saves disk and time)")
    args = ap.parse_args(argv)
    cfg = SyntheticConfig(azimuth_half_deg=args.azimuth_half_deg)
    files = write_dataset(args.out, args.sequences, args.frames, args.seed, args.val_fraction, cfg)
    print(f"wrote {len(files)} pairs under {Path(args.out) / 'scene_flow'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
