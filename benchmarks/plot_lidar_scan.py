"""Bird's-eye view PNG of one simulated scan: instances, object flow, and a flow check.

Left: one ``hdl64e`` scan of the benchmark highway scene (sensor frame), coloured by
instance (ground light grey, guard rails dark grey), with the actors' boxes and arrows
of their object motion over one frame (``compensate_ego=True`` flow, 1 in 25 points).
Right: a close-up of the actor with the largest yaw change: its points at t (blue),
the same points moved by the scene flow (orange, docs/architecture.md convention: into the sensor
frame of t+1) and the scan actually cast at t+1 (black dots) — orange must lie on black.

Run: python benchmarks/plot_lidar_scan.py [--out docs/img/lidar_bev.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lidar import highway_traffic  # noqa: E402  (also puts the checkout on sys.path)

from lidar_sim import Actor, Scene, cast_scan, get_lidar_spec, scene_flow  # noqa: E402


def box_outline(box: np.ndarray, pose_world_from_sensor: np.ndarray) -> np.ndarray:
    """(5, 2) closed BEV outline of a world box, in the sensor frame."""
    c, s = np.cos(box[6]), np.sin(box[6])
    loc = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]]) * box[3:5] / 2
    xy = loc @ np.array([[c, s], [-s, c]]) + box[:2]
    inv = np.linalg.inv(pose_world_from_sensor)
    return xy @ inv[:2, :2].T + inv[:2, 3]


def with_turning_actor(scenes):
    """Make actor 1 turn hard (0.3 rad per frame) so the yaw part of the flow shows."""
    out = []
    for f, sc in enumerate(scenes):
        acts = list(sc.actors)
        a = next(a for a in acts if a.actor_id == 1)
        b = a.box.copy()
        b[:2] = [5012.0 + 2.0 * f, 2.0 + 1.0 * f]  # lane 0, 12 m ahead of the ego
        b[6] = 0.6 + 0.3 * f
        acts[acts.index(a)] = Actor(1, a.category, b, a.shape)
        out.append(Scene(acts, sc.ground_z, sc.structures))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/lidar_bev.png")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    spec = get_lidar_spec("hdl64e")
    scenes, poses = highway_traffic(args.seed, frames=2)
    scenes = with_turning_actor(scenes)
    rng = np.random.default_rng(args.seed)
    scan = cast_scan(scenes[0], spec, poses[0], rng, exclude_ids=[0])
    scan1 = cast_scan(scenes[1], spec, poses[1], rng, exclude_ids=[0])
    flow_obj = scene_flow(scan, scenes[0], scenes[1], poses[0], poses[1], compensate_ego=True)
    flow = scene_flow(scan, scenes[0], scenes[1], poses[0], poses[1])
    xyz, inst = scan.points[:, :3], scan.instance

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(17, 6), gridspec_kw={"width_ratios": [2.3, 1]})
    lim = 60.0
    near = (np.abs(xyz[:, 0]) < lim * 1.4) & (np.abs(xyz[:, 1]) < lim / 2)
    g, st = near & scan.ground, near & (inst < 0) & ~scan.ground
    ax.scatter(xyz[g, 0], xyz[g, 1], s=0.2, c="0.85", rasterized=True)
    ax.scatter(xyz[st, 0], xyz[st, 1], s=0.6, c="0.35", rasterized=True, label="guard rail")
    cmap = plt.get_cmap("tab20")
    for a in scenes[0].actors:
        if a.actor_id == 0:
            continue
        m = inst == a.actor_id
        col = cmap(a.actor_id % 20)
        ol = box_outline(a.box, poses[0])
        ax.plot(ol[:, 0], ol[:, 1], lw=0.8, c=col)
        if m.any():
            ax.scatter(xyz[m, 0], xyz[m, 1], s=1.0, color=col, rasterized=True)
            sel = np.flatnonzero(m)[:: max(1, m.sum() // 6)]
            ax.quiver(xyz[sel, 0], xyz[sel, 1], flow_obj[sel, 0], flow_obj[sel, 1], angles="xy",
                      scale_units="xy", scale=1.0, width=0.001, headwidth=4, color="k")  # fmt: skip
    ax.plot(*box_outline(scenes[0].get(0).box, poses[0]).T, c="r", lw=1.2, label="ego (excluded)")
    ax.set(xlim=(-lim * 1.4, lim * 1.4), ylim=(-lim / 2, lim / 2), aspect="equal",
           xlabel="x forward [m] (sensor frame t)", ylabel="y left [m]")  # fmt: skip
    ax.set_title(f"hdl64e scan: {len(scan)} points, {int((inst >= 0).sum())} on actors; "
                 "arrows: object motion in 0.1 s (ego-compensated flow)")  # fmt: skip
    ax.legend(loc="upper right", fontsize=8, markerscale=8)

    m = inst == 1
    p1 = xyz[m] + flow[m]
    m1 = scan1.instance == 1
    ax2.scatter(xyz[m, 0], xyz[m, 1], s=3, c="tab:blue", label="actor 1 at t (frame t)")
    ax2.scatter(p1[:, 0], p1[:, 1], s=8, c="tab:orange", label="t + flow (frame t+1)")
    ax2.scatter(scan1.xyz[m1, 0], scan1.xyz[m1, 1], s=1, c="k", label="scan at t+1 (frame t+1)")
    ax2.plot(*box_outline(scenes[1].get(1).box, poses[1]).T, c="k", lw=0.8)
    ax2.plot(*box_outline(scenes[0].get(1).box, poses[0]).T, c="tab:blue", lw=0.8)
    ax2.set(aspect="equal", xlabel="x [m]", ylabel="y [m]",
            title="turning actor 1 (yaw +0.3 rad/frame)")  # fmt: skip
    ax2.legend(fontsize=8, markerscale=3)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
