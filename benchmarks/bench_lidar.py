"""Benchmark: one full LiDAR frame with labels and exact scene flow.

Scene: 30 actors (cars and trucks, low-poly meshes) on a 4-lane highway around the ego
at x ~ 5 km (so sensor-centred casting is exercised), analytic ground, guard rails on
both road edges. Each frame: ``cast_scan`` + ``scene_flow`` to the next frame's state.

Run (one core):  taskset -c 0 python benchmarks/bench_lidar.py [--lidar hdl64e]
Prints ms per frame, rays per second and frame time / sensor period. With
``--compare-trimesh`` it also times trimesh's Embree convenience call on the same rays,
with ``--rolling`` the rolling-shutter variant (``cast_scan_rolling``).

``--parts`` times what the KITTI-like sensor costs, part by part, frame by frame in turn
(so that a shared machine's load hits every variant alike), and prints the best-of-N CPU
time of each: ``hdl64e-ideal``; ``hdl64e`` (real elevations, return model, intensity);
plus urban clutter (sidewalks, street lights, trees with porous crowns, hedges along both
road edges); plus a rough terrain (bumps 0.02 m and a swell of 0.12 m, ``ROUGH``); plus a
verge of sd 0.2 m beyond the sidewalks' back edges (``VERGE``): envs' default terrain, the
full-realism frame. ``--parts --against CHECKOUT`` runs the
same on another checkout (an older commit's worktree) and this one alternately,
``--rounds`` times.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a plain checkout
from lidar_sim import (
    Actor,
    Scene,
    Terrain,
    barrier_segments,
    cast_scan,
    cast_scan_rolling,
    get_lidar_spec,
    scene_flow,
    sensor_pose,
)  # noqa: E402


def highway_traffic(seed: int, n: int = 30, frames: int = 21, dt: float = 0.1):
    """Scenes and ego sensor poses over ``frames`` steps: ``n`` vehicles (+ ego, id 0) on a
    straight 4-lane road (world frame, lanes at y = 2, 6, 10, 14 m), guard rails at y = 0
    and 16 m. Vehicles keep lanes at per-lane speeds, spaced so that boxes never overlap."""
    rng = np.random.default_rng(seed)
    lanes = np.array([2.0, 6.0, 10.0, 14.0])
    lane_speed = np.array([22.0, 25.0, 27.0, 29.0])
    ego_x0, ego_lane, ego_speed = 5000.0, 1, 25.0
    lane = np.arange(n) % 4
    truck = rng.random(n) < 0.2
    dims = np.where(truck[:, None], [10.0, 2.5, 3.2], [4.5, 1.9, 1.5])
    x0 = np.zeros(n)
    for k in range(4):
        members = np.flatnonzero(lane == k)
        x = ego_x0 - 85.0
        for i in members:
            x += rng.uniform(14.0, 26.0)
            if k == ego_lane and abs(x - ego_x0) < 14.0:
                x = ego_x0 + 14.0
            x0[i] = x
    speed = lane_speed[lane] + rng.uniform(-0.3, 0.3, n)
    yaw_amp = rng.uniform(-0.05, 0.05, n)
    bars = barrier_segments([[4000, 0.0], [6000, 0.0]]) + barrier_segments(
        [[4000, 16.0], [6000, 16.0]], first_id=1000
    )
    scenes, ego_poses = [], []
    for f in range(frames):
        t = f * dt
        ego_x = ego_x0 + ego_speed * t
        actors = [Actor(0, "Car", [ego_x, lanes[ego_lane], 0.75, 4.5, 1.9, 1.5, 0.0], "car")]
        for i in range(n):
            box = [x0[i] + speed[i] * t, lanes[lane[i]] + 0.2 * np.sin(3 * t + i),
                   dims[i, 2] / 2, *dims[i], yaw_amp[i] * np.cos(3 * t + i)]  # fmt: skip
            cat, shape = ("Truck", "truck") if truck[i] else ("Car", "car")
            actors.append(Actor(i + 1, cat, box, shape))
        scenes.append(Scene(actors, ground_z=0.0, structures=bars))
        ego_poses.append(sensor_pose(ego_x, lanes[ego_lane], 0.0, 1.73))
    return scenes, ego_poses


CELL = 1.0  # [m] terrain lattice (envs' default)
CURB = 0.18  # [m] sidewalk top above the road (envs.roadside.CURB_HEIGHT)
ROUGH = dict(roughness_sd=0.02, undulation_sd=0.12, cell=CELL)  # envs' default bumps, swell
# and envs' default verge on the benchmark road (lane strip y = 0 .. 16 m, sidewalks' back
# edges 4.5 m beyond its edges), reached over a 2 m bank
VERGE = dict(verge_sd=0.2, verge_from=4.5, verge_ramp=2.0,
             road=((4000.0, 8.0, 6000.0, 8.0, 8.0),))


def urban_clutter(seed: int) -> list[Actor]:
    """Static street furniture along both edges of the benchmark road (y = 0 and 16 m):
    raised sidewalks (ground), street lights every 30 m, trees every 12 m (trunk and
    porous crown), hedges every 6 m (70 %, 1-2.5 m high), between x = 4000 and 6000 m."""
    rng = np.random.default_rng(seed)
    out = list(barrier_segments([[4000, -3.0], [6000, -3.0]], height=CURB, thickness=3.0,
                                category="Sidewalk"))
    out += barrier_segments([[4000, 19.0], [6000, 19.0]], height=CURB, thickness=3.0,
                            category="Sidewalk")
    for side, y_in, sign in ((0, -1.9, -1.0), (1, 17.9, 1.0)):
        for x in np.arange(4000.0, 6000.0, 30.0) + 7 * side:
            out.append(Actor(0, "Pole", [x, y_in, CURB + 3.5, 0.2, 0.2, 7.0, 0.0]))
        for x in np.arange(4003.0, 6000.0, 12.0) + 5 * side:
            y = y_in + sign * 1.7
            h = rng.uniform(1.8, 3.0)
            out.append(Actor(0, "Trunk", [x, y, CURB + h / 2, 0.3, 0.3, h, 0.0]))
            d, c = rng.uniform(2.5, 5.0), rng.uniform(2.0, 4.0)
            out.append(Actor(0, "Vegetation", [x, y, CURB + h - 0.3 + c / 2, d, d, c, 0.0],
                             "foliage"))
        for x in np.arange(4001.0, 6000.0, 6.0):
            if rng.uniform() < 0.7:  # envs.roadside's HEDGE_PROB, heights 1-2.5 m
                y, h = y_in + sign * 3.6, rng.uniform(1.0, 2.5)
                out.append(Actor(0, "Vegetation", [x, y, h / 2, 3.0, 1.3, h, 0.0], "foliage"))
    return out


def time_parts(args) -> None:
    """Best-of-N CPU time of a frame (cast + flow) for each part of the KITTI-like sensor."""
    scenes, poses = highway_traffic(args.seed, frames=args.frames + 1)
    clutter = urban_clutter(args.seed)
    rough = Terrain(seed=args.seed, **ROUGH)
    verge = Terrain(seed=args.seed, **ROUGH, **VERGE)

    # one structures tuple for the cluttered variants, as an env keeps one: the static scene
    # cache (lidar_sim.static) then holds every variant's scene at once
    static = tuple(scenes[0].structures) + tuple(clutter)

    def variant(terrain):
        return [Scene(s.actors, 0.0, static, terrain) for s in scenes]

    variants = {
        "hdl64e-ideal": (get_lidar_spec("hdl64e-ideal"), scenes),
        "hdl64e (sensor model)": (get_lidar_spec("hdl64e"), scenes),
        "+ urban clutter": (get_lidar_spec("hdl64e"), variant(None)),
        "+ rough terrain": (get_lidar_spec("hdl64e"), variant(rough)),
        "+ verge (full realism)": (get_lidar_spec("hdl64e"), variant(verge)),
    }
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    rng = np.random.default_rng(args.seed)
    for spec, sc in variants.values():
        cast_scan(sc[0], spec, poses[0], rng, exclude_ids=[0])  # warm-up
    for f in range(args.frames):
        for name, (spec, sc) in variants.items():
            c0 = time.process_time()
            scan = cast_scan(sc[f], spec, poses[f], rng, exclude_ids=[0])
            scene_flow(scan, sc[f], sc[f + 1], poses[f], poses[f + 1])
            cpu[name].append(time.process_time() - c0)
    print(f"{args.frames} frames each, 30 actors, CPU time per frame (cast + flow), 1 thread")
    base = None
    for name, ts in cpu.items():
        best, med = 1e3 * min(ts), 1e3 * float(np.median(ts))
        extra = "" if base is None else f"  (+{best - base:5.2f} ms on the line above)"
        print(f"{name:26s} best {best:6.2f} ms  median {med:6.2f} ms{extra}")
        base = best


def time_against(args) -> None:
    """``--parts`` of this checkout and of ``--against`` (another checkout's root, e.g. a
    ``git worktree`` of an older commit), run alternately ``--rounds`` times as
    subprocesses on the same core, so that a shared machine's load hits both alike; prints
    the best round of each variant and its ratio to the other checkout's
    ``hdl64e-ideal``."""
    import re
    import subprocess

    here = Path(__file__).resolve()
    scripts = {"this": here, "against": Path(args.against).resolve() / "benchmarks" / here.name}
    best: dict[str, dict[str, float]] = {k: {} for k in scripts}
    for _ in range(args.rounds):
        for who, script in scripts.items():
            out = subprocess.run([sys.executable, str(script), "--parts", "--frames",
                                  str(args.frames), "--seed", str(args.seed)],
                                 capture_output=True, text=True, check=True,
                                 cwd=script.parents[1]).stdout
            for line in out.splitlines():
                m = re.match(r"(.+?)\s+best\s+([\d.]+) ms", line)
                if m:
                    name = m.group(1).strip()
                    best[who][name] = min(best[who].get(name, np.inf), float(m.group(2)))
    ref = best["against"].get("hdl64e-ideal", np.nan)
    print(f"best of {args.rounds} rounds x {args.frames} frames, CPU ms per frame "
          f"(ratio to --against's hdl64e-ideal {ref:.2f} ms)")
    for name in best["this"]:
        a, b = best["against"].get(name, np.nan), best["this"][name]
        print(f"{name:26s} against {a:6.2f}  this {b:6.2f}  ({b / ref:.2f})")


def trimesh_time(scene: Scene, spec, pose: np.ndarray, exclude: int) -> float:
    """Seconds for trimesh's Embree ``intersects_first`` on the same geometry (no ground)."""
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    rot, origin = pose[:3, :3], pose[:3, 3]
    t0 = time.perf_counter()
    meshes = [
        trimesh.Trimesh((a.vertices_world() - origin) @ rot, a.faces, process=False)
        for a in [a for a in scene.actors if a.actor_id != exclude] + list(scene.structures)
    ]
    mesh = trimesh.util.concatenate(meshes)
    dirs = spec.ray_directions()
    RayMeshIntersector(mesh).intersects_id(
        np.zeros_like(dirs), dirs, multiple_hits=False, return_locations=True
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lidar", default="hdl64e")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare-trimesh", action="store_true")
    ap.add_argument("--rolling", action="store_true", help="also time rolling-shutter scans")
    ap.add_argument("--parts", action="store_true",
                    help="time the parts of the KITTI-like sensor (see the module doc)")
    ap.add_argument("--against", metavar="CHECKOUT",
                    help="with --parts: also time another checkout's benchmark, alternately")
    ap.add_argument("--rounds", type=int, default=5, help="rounds of --against (5)")
    args = ap.parse_args()
    if args.parts and args.against:
        time_against(args)
        return
    if args.parts:
        time_parts(args)
        return

    spec = get_lidar_spec(args.lidar)
    scenes, poses = highway_traffic(args.seed, frames=args.frames + 1)
    rng = np.random.default_rng(args.seed)
    cast_scan(scenes[0], spec, poses[0], rng, exclude_ids=[0])  # warm-up (first call slower)
    t_cast, t_flow, t_cpu, n_pts, n_lab = [], [], [], [], []
    for f in range(args.frames):
        c0 = time.process_time()
        t0 = time.perf_counter()
        scan = cast_scan(scenes[f], spec, poses[f], rng, exclude_ids=[0])
        t1 = time.perf_counter()
        scene_flow(scan, scenes[f], scenes[f + 1], poses[f], poses[f + 1])
        t2 = time.perf_counter()
        t_cpu.append(time.process_time() - c0)
        t_cast.append(t1 - t0)
        t_flow.append(t2 - t1)
        n_pts.append(len(scan))
        n_lab.append(int((scan.instance >= 0).sum()))
    cast_ms, flow_ms = 1e3 * np.median(t_cast), 1e3 * np.median(t_flow)
    frame = 1e3 * np.add(t_cast, t_flow)
    total_ms, best_ms, cpu_ms = np.median(frame), frame.min(), 1e3 * np.median(t_cpu)
    print(f"lidar {spec.name}: {spec.n_rays} rays/frame, {args.frames} frames, 30 actors + "
          f"ground + {len(scenes[0].structures)} barrier boxes")  # fmt: skip
    print(f"points/frame {np.mean(n_pts):.0f} (on actors {np.mean(n_lab):.0f})")
    mrays = spec.n_rays / 1e3  # rays per ms / 1e3 = M rays/s
    print(f"cast_scan  median {cast_ms:6.2f} ms  ({mrays / cast_ms:.1f} M rays/s)")
    print(f"scene_flow median {flow_ms:6.2f} ms")
    ratio = total_ms / (1e3 * spec.period)
    print(
        f"frame      median {total_ms:6.2f} ms  ({mrays / total_ms:.1f} M rays/s)  "
        f"frame/period = {ratio:.3f}  ({1 / ratio:.1f}x real time)"
    )
    print(f"frame      min    {best_ms:6.2f} ms, CPU time median {cpu_ms:6.2f} ms (1 thread)")
    if args.rolling:
        t_roll = []
        for f in range(min(args.frames, 10)):
            t0 = time.perf_counter()
            scan = cast_scan_rolling(scenes[f], scenes[f + 1], spec, poses[f], poses[f + 1], rng,
                                     exclude_ids=[0])  # fmt: skip
            scene_flow(scan, scenes[f], scenes[f + 1], poses[f], poses[f + 1])
            t_roll.append(time.perf_counter() - t0)
        roll_ms = 1e3 * np.median(t_roll)
        print(f"rolling shutter (cast_scan_rolling + flow) median {roll_ms:6.2f} ms"
              f"  ({roll_ms / total_ms:.1f}x the plain frame)")  # fmt: skip
    if args.compare_trimesh:
        tt = np.median([trimesh_time(scenes[f], spec, poses[f], 0) for f in range(5)]) * 1e3
        print(f"trimesh intersects_id (labels+locations, no ground, no flow) median {tt:6.2f} ms"
              f"  -> raw-embreex cast_scan is {tt / cast_ms:.2f}x faster")  # fmt: skip


if __name__ == "__main__":
    main()
