"""Speed of flowmot.flow: point ops (torch vs scipy), FlowNet3D forward/training
step, estimator per pair at 6000 + 6000 points, training throughput.

Run: ``python benchmarks/bench_flow.py [--threads 2] [--skip-full-train] [--device cuda]``;
``--estimators-only [--kitti DRIVE] [--sim ROOT] [--checkpoint CKPT]`` times every registered
estimator on real tracker inputs instead (the non-ground points of the expanded field of
view of KITTI raw scans, and of a simulated root's pairs).
Prints one line per figure; ratios come from the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from scipy.spatial import cKDTree

from flowmot.flow import ops
from flowmot.flow.estimators import FlowNet3DEstimator, make_estimator
from flowmot.flow.model import FlowNet3D, FlowNet3DConfig, small_config


def best_of(fn, repeat: int = 3) -> float:
    """Minimum wall time of ``repeat`` calls after one warm-up (seconds)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def lidar_like(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = rng.uniform(3, 50, n)
    a = rng.uniform(-0.9, 0.9, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-1.5, 2, n)], 1).astype(np.float32)


def bench_ops(dev: torch.device) -> None:
    pts = torch.from_numpy(lidar_like(6000, 0))[None].to(dev)
    q = pts[:, :1024]
    q2, r2 = pts[:, :256], pts[:, :1024]
    for label, (qq, rr, k) in {"1024 queries in 6000, k=16": (q, pts, 16),
                               "256 queries in 1024, k=64": (q2, r2, 64)}.items():
        for backend in (["columns", "dense"] if dev.type == "cpu" else ["dense"]):
            t = best_of(lambda b=backend, qq=qq, rr=rr, k=k: ops.knn(qq, rr, k, backend=b))
            print(f"knn {label}, {backend:>7}: {1e3 * t:8.2f} ms")
        if dev.type == "cpu":  # the reference the columns' answers equal
            qn, rn = qq[0].numpy(), rr[0].numpy()
            t = best_of(lambda qn=qn, rn=rn, k=k: cKDTree(rn, balanced_tree=False,
                                                           compact_nodes=False).query(qn, k=k))
            print(f"knn {label}, cKDTree: {1e3 * t:8.2f} ms (build + query)")
    t_fps = best_of(lambda: ops.farthest_point_sample(pts, 1024))
    print(f"FPS 6000 -> 1024 (default path, {dev.type}): {1e3 * t_fps:8.2f} ms")
    t_fps_t = best_of(lambda: ops._fps_torch(pts, 1024), repeat=1)
    print(f"FPS 6000 -> 1024 (plain torch loop): {1e3 * t_fps_t:8.2f} ms "
          f"(ratio torch/default {t_fps_t / t_fps:.1f}x)")
    if dev.type == "cpu":
        x = pts[0].numpy()

        def plain_numpy_fps():
            best = np.full(len(x), np.inf, np.float32)
            far = 0
            for _ in range(1024):
                d = x - x[far]
                best = np.minimum(best, np.einsum("ij,ij->i", d, d))
                far = int(best.argmax())
        t_np = best_of(plain_numpy_fps)
        print(f"FPS 6000 -> 1024 (plain NumPy loop): {1e3 * t_np:8.2f} ms "
              f"(ratio plain/default {t_np / t_fps:.1f}x)")


def bench_model(dev: torch.device, skip_full_train: bool) -> None:
    for name, cfg in (("full", FlowNet3DConfig()), ("small", small_config())):
        model = FlowNet3D(cfg).to(dev).eval()
        for n in (2048, 6000):
            p1 = torch.from_numpy(lidar_like(n, 1))[None].to(dev)
            p2 = torch.from_numpy(lidar_like(n, 2))[None].to(dev)
            with torch.no_grad():
                t = best_of(lambda m=model, a=p1, b=p2: m(a, b))
            print(f"forward {name:>5}, B=1, N={n}: {1e3 * t:8.1f} ms")
    steps = [("small", small_config(), 8, 4096)]
    if not skip_full_train:
        steps.insert(0, ("full", FlowNet3DConfig(), 16, 2048))
    for name, cfg, b, n in steps:
        model = FlowNet3D(cfg).to(dev).train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        p1 = torch.randn(b, n, 3, device=dev) * 10
        p2 = p1 + 0.5

        def step(m=model, o=opt, a=p1, c=p2):
            loss = (m(a, c) - 0.5).norm(dim=-1).mean()
            o.zero_grad()
            loss.backward()
            o.step()
        t = best_of(step, repeat=2)
        print(f"train step {name:>5}, B={b}, N={n}: {t:6.2f} s ({b / t:.2f} pairs/s)")


def bench_estimator(dev: torch.device) -> None:
    pc1, pc2 = lidar_like(12000, 3), lidar_like(12000, 4)
    try:
        est = make_estimator("flownet3d", device=dev.type)
        label = "shipped checkpoint"
    except Exception:  # no checkpoint yet: time an untrained small model
        est = FlowNet3DEstimator(FlowNet3D(small_config()), device=dev.type)
        label = "untrained small model"
    t = best_of(lambda: est.estimate(pc1, pc2))
    print(f"estimate, {label}, 6000 + 6000 sampled of 12000 + 12000: {1e3 * t:8.1f} ms/pair")
    full = FlowNet3DEstimator(FlowNet3D(FlowNet3DConfig()), device=dev.type)
    t = best_of(lambda: full.estimate(pc1, pc2))
    print(f"estimate, full-size model, 6000 + 6000: {1e3 * t:8.1f} ms/pair")


def bench_estimators_on_inputs(kitti: str | None, sim: str | None, checkpoint: str | None,
                               pairs: int) -> None:
    """Median seconds per pair of each estimator on FlowMOT's real inputs."""
    clouds = []
    if kitti:
        from flowmot.kitti.raw import RawDrive
        from flowmot.preprocess import flow_input_points
        drive = RawDrive(kitti)
        for i in range(min(pairs, len(drive) - 1)):
            clouds.append(("kitti", flow_input_points(drive.points(i)).astype(np.float32),
                           flow_input_points(drive.points(i + 1)).astype(np.float32)))
    if sim:
        from flowmot.flow.data import load_pair, pair_files, prepare_pair
        for path in pair_files(sim, "val")[:pairs]:
            item = prepare_pair(load_pair(path))
            clouds.append(("sim", item.pc1, item.pc2))
    for source in sorted({c[0] for c in clouds}):
        sub = [c for c in clouds if c[0] == source]
        n = np.mean([len(c[1]) for c in sub])
        for name in ("zero", "nn", "icp", "flownet3d"):
            est = make_estimator(name, checkpoint if name == "flownet3d" else None)
            est.estimate(sub[0][1], sub[0][2])  # warm-up (imports, first-call costs)
            times = []
            for _, a, b in sub:
                t0 = time.perf_counter()
                est.estimate(a, b)
                times.append(time.perf_counter() - t0)
            print(f"{source} ({len(sub)} pairs, {n:.0f} points a cloud): {est.cache_key:<44} "
                  f"median {1e3 * np.median(times):7.1f} ms/pair, mean {1e3 * np.mean(times):7.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--skip-full-train", action="store_true")
    ap.add_argument("--estimators-only", action="store_true")
    ap.add_argument("--kitti", help="KITTI raw drive folder (for --estimators-only)")
    ap.add_argument("--sim", help="simulated root (for --estimators-only)")
    ap.add_argument("--checkpoint", help="FlowNet3D checkpoint (default: the shipped one)")
    ap.add_argument("--pairs", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    print(f"torch {torch.__version__}, {args.threads} threads, device {dev}")
    if args.estimators_only:
        bench_estimators_on_inputs(args.kitti, args.sim, args.checkpoint, args.pairs)
        return
    bench_ops(dev)
    bench_estimator(dev)
    bench_model(dev, args.skip_full_train)


if __name__ == "__main__":
    main()
