"""Benchmark: ``env.step`` per observation mode, and memory over many steps with resets.

Prints wall and CPU milliseconds per step (median and mean over ``--steps`` steps,
resets excluded, after a warm-up) for ``flowmot/<Scenario>Drive-v0`` in the
``points``, ``bev`` and ``truth`` modes and ``flowmot/<Scenario>DriveTracks-v0``
with FlowMOT (the exact ``truth`` flow, the box ``oracle`` flow, and ``icp`` where that
estimator is registered) and AB3DMOT, and the tracks ids with the data envs' rough terrain
and with the idealised sensor (what those choices cost). CPU time is the steadier figure
on a shared machine. Then ``--rss-steps`` steps in one mode with a reset at each episode end,
printing the resident set size ten times (at least every 100 steps). With ``--breakdown``,
the ``icp`` case also prints the CPU milliseconds a step of each stage of the flow (the
estimator's and the odometry's methods, timed where they are called; nested stages count
in their callers too).

Usage (one core, as the targets are stated):
    PYTHONPATH=. taskset -c 0 python benchmarks/bench_env.py [--steps 100] [--scenario highway]
        [--lidar hdl64e] [--rss-steps 5000] [--rss-mode truth] [--cases icp ...] [--breakdown]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from envs import DRIVE_SCENARIO_IDS
from envs.lidar_env import LidarTrafficEnv
from flowmot.flow.estimators import ESTIMATORS
from flowmot.rl import TRACKS_IDS

TERRAIN = {key: LidarTrafficEnv.default_config()[key]
           for key in ("terrain_roughness", "terrain_undulation", "terrain_verge")}


def cases(scenario: str) -> list[tuple[str, str, dict, dict]]:
    """(label, env id, config, make kwargs) of every case timed."""
    drive = DRIVE_SCENARIO_IDS[scenario]
    tracks = _tracks_id(scenario)
    out = [("points", drive, {"observation": "points"}, {}),
           ("bev", drive, {"observation": "bev"}, {}),
           ("truth", drive, {}, {}),
           ("tracks flowmot truth flow", tracks, {}, {}),
           ("tracks flowmot box oracle", tracks, {}, {"flow": "oracle"}),
           ("tracks ab3dmot", tracks, {}, {"tracker": "ab3dmot"}),
           # the data envs' rough terrain, which the DriveTracks ids leave out (flowmot.rl)
           ("tracks flowmot, rough terrain", tracks, TERRAIN, {}),
           ("tracks flowmot oracle, rough", tracks, TERRAIN, {"flow": "oracle"}),
           # the idealised sensor (no return model, 120 m): the cheaper scan (docs/rl.md)
           ("tracks flowmot oracle, ideal", tracks, {"lidar": "hdl64e-ideal"},
            {"flow": "oracle"})]
    if "icp" in ESTIMATORS:
        out.append(("tracks flowmot icp", tracks, {}, {"flow": "icp"}))
    return out


def _tracks_id(scenario: str) -> str:
    return next(env_id for env_id, name in TRACKS_IDS.items() if name == scenario)


def time_steps(env: gym.Env, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU seconds of each of ``steps`` steps (IDLE; resets not timed)."""
    env.reset(seed=seed)
    for _ in range(3):  # warm-up (first casts build caches)
        env.step(1)
    wall, cpu = [], []
    while len(wall) < steps:
        w0, c0 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(1)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
        if terminated or truncated:
            env.reset()
    return np.array(wall), np.array(cpu)


#: (owner module, class or None, attribute) of each stage ``--breakdown`` times
ICP_STAGES = (("flowmot.flow.icp", "IcpFlowEstimator", "_flow"),
              ("flowmot.flow.icp", "IcpFlowEstimator", "_align_clusters"),
              ("flowmot.flow.icp", "IcpFlowEstimator", "_best_fits"),
              ("flowmot.flow.icp", "IcpFlowEstimator", "_icp_matches"),
              ("flowmot.flow.icp", "IcpFlowEstimator", "_starts"),
              ("flowmot.flow.icp", "IcpFlowEstimator", "_fresh"),
              ("flowmot.flow.icp", None, "dbscan_labels"),
              ("flowmot.flow.icp", None, "voxel_labels"),
              ("flowmot.flow.icp", None, "near_cells"),
              ("flowmot.flow.icp", None, "cloud_columns"),
              ("flowmot.flow.neighbours", "Columns", "nearest"),
              ("flowmot.flow.neighbours", "Columns", "any_within"),
              ("flowmot.flow.odometry", "Odometry", "register"),
              ("flowmot.flow.odometry", "Odometry", "_track"),
              ("flowmot.flow.odometry", "Odometry", "_refine"),
              ("flowmot.flow.odometry", None, "inlier_share"))


def time_stages(stages=ICP_STAGES) -> dict[str, float]:
    """Wrap each stage so that its CPU seconds add up in the returned mapping (by name)."""
    import importlib

    spent: dict[str, float] = {}
    for module_name, owner_name, attribute in stages:
        module = importlib.import_module(module_name)
        owner = getattr(module, owner_name) if owner_name else module
        if not hasattr(owner, attribute):
            continue
        inner, name = getattr(owner, attribute), f"{owner_name or module_name}.{attribute}"

        def timed(*args, _inner=inner, _name=name, **kwargs):
            start = time.process_time()
            try:
                return _inner(*args, **kwargs)
            finally:
                spent[_name] = spent.get(_name, 0.0) + time.process_time() - start

        setattr(owner, attribute, timed)
    return spent


def rss_mib() -> float:
    """Resident set size of this process [MiB] (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--scenario", default="highway", choices=sorted(DRIVE_SCENARIO_IDS))
    parser.add_argument("--lidar", default="hdl64e")
    parser.add_argument("--rss-steps", type=int, default=5000)
    parser.add_argument("--rss-mode", default="truth",
                        choices=["points", "bev", "truth", "tracks"])
    parser.add_argument("--cases", nargs="+", default=None, metavar="TEXT",
                        help="time only the cases whose label contains one of these")
    parser.add_argument("--breakdown", action="store_true",
                        help="also print the CPU ms a step of each stage of the icp flow")
    args = parser.parse_args()
    affinity = sorted(os.sched_getaffinity(0))
    print(f"cores usable: {affinity}; load average {os.getloadavg()[0]:.1f}; "
          f"{args.scenario}, {args.lidar}")
    print(f"{'mode':30s} {'wall ms/step':>20s} {'CPU ms/step':>20s}")
    print(f"{'':30s} {'median':>10s}{'mean':>10s} {'median':>10s}{'mean':>10s}")
    for label, env_id, config, kwargs in cases(args.scenario):
        if args.cases and not any(text in label for text in args.cases):
            continue
        env = gym.make(env_id, config={"lidar": args.lidar, **config}, **kwargs)
        spent = time_stages() if args.breakdown and kwargs.get("flow") == "icp" else None
        wall, cpu = time_steps(env, args.steps)
        env.close()
        print(f"{label:30s} {np.median(wall) * 1e3:10.1f}{wall.mean() * 1e3:10.1f} "
              f"{np.median(cpu) * 1e3:10.1f}{cpu.mean() * 1e3:10.1f}", flush=True)
        for name, seconds in sorted((spent or {}).items(), key=lambda kv: -kv[1]):
            # the warm-up steps count too: divided by every step the stage ran in
            print(f"  {name:40s} {seconds / (args.steps + 3) * 1e3:8.1f} CPU ms/step")
    if args.rss_steps <= 0:
        return
    tracks = args.rss_mode == "tracks"
    env_id = _tracks_id(args.scenario) if tracks else DRIVE_SCENARIO_IDS[args.scenario]
    config = {"lidar": args.lidar} if tracks else {"lidar": args.lidar,
                                                   "observation": args.rss_mode}
    env = gym.make(env_id, config=config)
    env.reset(seed=0)
    resets, start = 0, rss_mib()
    print(f"RSS over {args.rss_steps} steps ({env_id}, {args.rss_mode}): start {start:.0f} MiB")
    for step in tqdm(range(1, args.rss_steps + 1), desc="rss", mininterval=5):
        _, _, terminated, truncated, _ = env.step(int(step % 5))
        if terminated or truncated:
            env.reset()
            resets += 1
        if step % max(100, args.rss_steps // 10) == 0:
            tqdm.write(f"  step {step:5d}: RSS {rss_mib():7.1f} MiB after {resets} resets")
    env.close()


if __name__ == "__main__":
    main()
