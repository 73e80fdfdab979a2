"""Closed-loop study: does the tracker's error change how a policy drives?

1. Train PPO (stable-baselines3, MlpPolicy) on ``flowmot/HighwayDrive-v0`` with
   the ``truth`` rows for ``--train-steps`` env steps (truth steps are cheap), and on
   ``flowmot/HighwayDriveTracks-v0`` with FlowMOT and with AB3DMOT as the perception
   (``tracks`` rows) for ``--tracks-train-steps``; one training seed each. The truth
   run is also evaluated when it has had the tracks runs' budget, so policies of equal
   budget are compared too.
2. Evaluate each policy on its own observation, and the fully trained truth policy
   under every observation, at 10 and 5 Hz (the 5 Hz env keeps the same traffic
   and simulation frequency; the policy and the tracker act every 0.2 s), over
   ``--episodes`` evaluation seeds (the same seeds for every row). Baselines on
   the same seeds: always IDLE, and uniform random actions.

Metrics per episode: mean reward per step (highway-env's normalised reward, in
[0, 1], over the steps driven: it favours crashing early, since a crashed episode's
remaining steps do not count), reward per scheduled step (the return over the
episode's full ``--duration`` at the frame rate: a crash earns 0 for the rest, so it
does not pay to crash fast), crash (the episode ended by a collision), steps driven,
mean ego speed [m/s]. Every row keeps its per-episode figures, and the rows share
their evaluation seeds, so differences are tested paired: each policy row against
IDLE, and the fully trained truth policy under each tracks observation against truth
at the same rate (crash: exact McNemar test on the discordant episodes; the other
metrics: Wilcoxon signed-rank). A results JSON without per-episode figures gets the
unpaired tests (Fisher's exact test on crash counts, Welch's t-test from the means
and standard deviations). Prints the table and the tests, writes the results as JSON
and a PNG.

Usage:
    PYTHONPATH=. python benchmarks/rl_closed_loop.py [--train-steps 20000]
        [--tracks-train-steps 4096] [--episodes 10] [--duration 15] [--gamma 0.97]
        [--out docs/img/rl_closed_loop.png]
    PYTHONPATH=. python benchmarks/rl_closed_loop.py --analyse docs/img/rl_closed_loop.json
        (the tests of a results JSON, nothing trained)

The JSON next to the PNG is rewritten after every row, so an interrupted run keeps
the rows it finished.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy import stats
from tqdm import tqdm

import envs  # noqa: F401
import flowmot.rl  # noqa: F401  (registers the DriveTracks ids)
from flowmot.io import atomic_write_text

OBSERVATIONS = {  # label -> (env id, make kwargs)
    "truth": ("flowmot/HighwayDrive-v0", {}),
    "tracks FlowMOT": ("flowmot/HighwayDriveTracks-v0", {"tracker": "flowmot"}),
    "tracks AB3DMOT": ("flowmot/HighwayDriveTracks-v0", {"tracker": "ab3dmot"}),
}


def make(label: str, hz: float, duration: float) -> gym.Env:
    env_id, kwargs = OBSERVATIONS[label]
    return gym.make(env_id, config={"frame_rate": hz, "duration": duration}, **kwargs)


def make_ppo(env: gym.Env, seed: int, gamma: float = 0.97):
    """PPO as the study trains it (gamma 0.97: a ~3 s horizon at 10 Hz, enough to see a
    crash coming; highway-env's examples act at 1-2 Hz with gamma 0.8)."""
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", env, n_steps=512, batch_size=64, n_epochs=10, gamma=gamma,
               learning_rate=5e-4, policy_kwargs={"net_arch": [64, 64]}, seed=seed,
               device="cpu", verbose=0)


def learn(model, steps: int) -> float:
    """Train ``model`` ``steps`` more env steps; wall seconds."""
    start = time.perf_counter()
    model.learn(total_timesteps=steps, progress_bar=False, reset_num_timesteps=False)
    return time.perf_counter() - start


def evaluate(policy, label: str, hz: float, duration: float, seeds: list[int],
             desc: str) -> dict[str, list[float]]:
    """Per-episode metrics of ``policy(obs, seed) -> action`` (module doc)."""
    env = make(label, hz, duration)
    scheduled = env.unwrapped.max_steps
    out: dict[str, list[float]] = {"reward": [], "score": [], "crash": [], "steps": [],
                                   "speed": []}
    for seed in tqdm(seeds, desc=desc, leave=False):
        obs, info = env.reset(seed=seed)
        rewards, speeds, crashed = [], [info["speed"]], False
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs, seed))
            rewards.append(reward)
            speeds.append(info["speed"])
            crashed = crashed or bool(info["crashed"])
            if terminated or truncated:
                break
        out["reward"].append(float(np.mean(rewards)))
        out["score"].append(float(np.sum(rewards) / scheduled))
        out["crash"].append(float(crashed))
        out["steps"].append(float(len(rewards)))
        out["speed"].append(float(np.mean(speeds)))
    env.close()
    return out


def paired_p(metric: str, a: list[float], b: list[float]) -> float:
    """Two-sided p of a paired difference between two rows on the same seeds: exact
    McNemar for ``crash`` (binomial test of the discordant episodes), else Wilcoxon
    signed-rank (1.0 where the rows agree in every episode)."""
    x, y = np.asarray(a), np.asarray(b)
    if metric == "crash":
        only_a, only_b = int(np.sum((x == 1) & (y == 0))), int(np.sum((x == 0) & (y == 1)))
        n = only_a + only_b
        return 1.0 if n == 0 else float(stats.binomtest(only_a, n, 0.5).pvalue)
    if np.all(x == y):
        return 1.0
    return float(stats.wilcoxon(x, y).pvalue)


def unpaired_p(metric: str, a: dict, b: dict) -> float:
    """Two-sided p from two rows' summaries only: Fisher's exact test on the crash
    counts, Welch's t-test from the means and (population) standard deviations."""
    n_a, n_b = a["episodes"], b["episodes"]
    if metric == "crash":
        k_a, k_b = round(a["crash_mean"] * n_a), round(b["crash_mean"] * n_b)
        return float(stats.fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]]).pvalue)
    sd_a = a[f"{metric}_std"] * np.sqrt(n_a / (n_a - 1))
    sd_b = b[f"{metric}_std"] * np.sqrt(n_b / (n_b - 1))
    if sd_a == sd_b == 0:
        return 1.0 if a[f"{metric}_mean"] == b[f"{metric}_mean"] else 0.0
    return float(stats.ttest_ind_from_stats(a[f"{metric}_mean"], sd_a, n_a,
                                            b[f"{metric}_mean"], sd_b, n_b,
                                            equal_var=False).pvalue)


def comparisons(rows: list[dict]) -> list[dict]:
    """The tests of the module doc: each policy row vs IDLE, and the trained truth
    policy under tracks vs under truth at the same rate; paired where both rows keep
    per-episode figures."""
    idle = next((r for r in rows if r["policy"] == "IDLE"), None)
    pairs = [(r, idle) for r in rows if idle is not None and r is not idle]
    truth_rows = {r["hz"]: r for r in rows if r["observation"] == "truth"
                  and r["policy"].startswith("PPO(truth")}
    pairs += [(r, truth_rows[r["hz"]]) for r in rows
              if r["observation"] != "truth" and r["policy"].startswith("PPO(truth")
              and r["hz"] in truth_rows and r["policy"] == truth_rows[r["hz"]]["policy"]]
    out = []
    for row, ref in pairs:
        paired = "per_episode" in row and "per_episode" in ref
        metrics = [m for m in ("crash", "reward", "score", "speed")
                   if f"{m}_mean" in row and f"{m}_mean" in ref]
        tests = {m: (paired_p(m, row["per_episode"][m], ref["per_episode"][m]) if paired
                     else unpaired_p(m, row, ref)) for m in metrics}
        out.append({"row": _row_name(row), "against": _row_name(ref),
                    "test": "paired" if paired else "unpaired", "p": tests})
    return out


def _row_name(row: dict) -> str:
    return f"{row['policy']} on {row['observation']} @ {row['hz']:g} Hz"


def print_comparisons(tests: list[dict]) -> None:
    print("two-sided p of the differences (paired: exact McNemar / Wilcoxon; unpaired: "
          "Fisher / Welch)")
    for t in tests:
        figures = "  ".join(f"{m} {p:.3g}" for m, p in t["p"].items())
        print(f"  {t['row']:52s} vs {t['against']:34s} [{t['test']}] {figures}")


def summary(result: dict[str, list[float]]) -> dict[str, float]:
    return {f"{k}_{s}": float(f(v)) for k, v in result.items()
            for s, f in (("mean", np.mean), ("std", np.std))}


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    from flowmot.viz import save_figure

    metrics = [("reward", "mean reward per step driven"),
               ("score", "reward per scheduled step"), ("crash", "crash rate"),
               ("speed", "mean ego speed [m/s]")]
    fig, axes = plt.subplots(1, len(metrics), figsize=(19, 4.8))
    labels = [f"{r['policy']}\non {r['observation']} @ {r['hz']:g} Hz" for r in rows]
    colours = ["#777777" if r["policy"] in ("IDLE", "random") else
               {"truth": "#1f77b4", "tracks FlowMOT": "#2ca02c",
                "tracks AB3DMOT": "#d62728"}[r["observation"]] for r in rows]
    hatches = ["//" if r["hz"] == 5 else "" for r in rows]
    y = np.arange(len(rows))
    for ax, (key, title) in zip(axes, metrics, strict=True):
        means = [r[f"{key}_mean"] for r in rows]
        stds = [r[f"{key}_std"] for r in rows]
        bars = ax.barh(y, means, xerr=stds, color=colours, capsize=3)
        for bar, hatch in zip(bars, hatches, strict=True):
            bar.set_hatch(hatch)
        ax.set_yticks(y, labels if key == "reward" else [""] * len(rows), fontsize=7)
        ax.invert_yaxis()
        ax.set_title(title)
        if key == "crash":
            ax.set_xlim(0.0, 1.05)
        ax.grid(axis="x", alpha=0.3)
    n = rows[0]["episodes"]
    fig.suptitle(f"PPO on HighwayDrive: truth vs tracks perception ({n} eval episodes per row, "
                 f"mean ± std; hatched = 5 Hz)", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-steps", type=int, default=20_000,
                        help="PPO env steps on truth")
    parser.add_argument("--tracks-train-steps", type=int, default=4096,
                        help="PPO env steps on each tracks observation (0: skip)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--duration", type=float, default=15.0, help="episode length [s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gamma", type=float, default=0.97, help="PPO discount per step")
    parser.add_argument("--out", type=Path, default=Path("docs/img/rl_closed_loop.png"))
    parser.add_argument("--analyse", type=Path, metavar="JSON",
                        help="only print the tests of an earlier run's results JSON")
    args = parser.parse_args()
    if args.analyse is not None:
        print_comparisons(comparisons(json.loads(args.analyse.read_text())["rows"]))
        return
    import torch

    torch.set_num_threads(1)  # a 64x64 MLP: more threads only contend with the env
    seeds = [1000 + args.seed * 100 + i for i in range(args.episodes)]
    rng = np.random.default_rng(args.seed)
    rows: list[dict] = []
    args.out.parent.mkdir(parents=True, exist_ok=True)

    def record(policy_name, obs_label, hz, result, **extra):
        row = {"policy": policy_name, "observation": obs_label, "hz": hz,
               "episodes": len(seeds), **summary(result), **extra,
               "per_episode": result}  # same seeds in every row: paired comparisons
        rows.append(row)
        print(f"{policy_name:26s} {obs_label:16s} {hz:4g} Hz  reward {row['reward_mean']:5.3f}"
              f" ± {row['reward_std']:5.3f}  per scheduled step {row['score_mean']:5.3f}  crash "
              f"{row['crash_mean']:.2f}  speed {row['speed_mean']:5.1f} m/s", flush=True)
        atomic_write_text(args.out.with_suffix(".json"), json.dumps(
            {"args": {k: str(v) for k, v in vars(args).items()}, "seeds": seeds,
             "rows": rows, "tests": comparisons(rows)}, indent=1) + "\n")

    def policy_of(model):
        return lambda obs, seed: int(model.predict(obs, deterministic=True)[0])

    record("IDLE", "truth", 10.0, evaluate(lambda o, s: 1, "truth", 10.0, args.duration, seeds,
                                           "IDLE"))
    record("random", "truth", 10.0, evaluate(lambda o, s: int(rng.integers(5)), "truth", 10.0,
                                             args.duration, seeds, "random"))
    small = min(args.tracks_train_steps, args.train_steps)
    truth_env = make("truth", 10.0, args.duration)
    truth_model = make_ppo(truth_env, args.seed, args.gamma)
    seconds = 0.0
    for budget in sorted({small, args.train_steps} - {0}):
        seconds += learn(truth_model, budget - truth_model.num_timesteps)
        print(f"trained PPO on truth: {budget} steps in {seconds:.0f} s", flush=True)
        record(f"PPO(truth, {budget})", "truth", 10.0,
               evaluate(policy_of(truth_model), "truth", 10.0, args.duration, seeds,
                        f"eval truth {budget}"), train_seconds=seconds, train_steps=budget)
    truth_env.close()
    act_truth = policy_of(truth_model)
    for hz in (10.0, 5.0):
        for label in OBSERVATIONS:
            if hz == 10.0 and label == "truth":
                continue  # already evaluated above
            record(f"PPO(truth, {args.train_steps})", label, hz,
                   evaluate(act_truth, label, hz, args.duration, seeds, f"{label} {hz:g} Hz"))
    for label in list(OBSERVATIONS)[1:] if args.tracks_train_steps > 0 else []:
        env = make(label, 10.0, args.duration)
        model = make_ppo(env, args.seed, args.gamma)
        seconds = learn(model, args.tracks_train_steps)
        env.close()
        print(f"trained PPO on {label}: {args.tracks_train_steps} steps in {seconds:.0f} s",
              flush=True)
        record(f"PPO({label}, {args.tracks_train_steps})", label, 10.0,
               evaluate(policy_of(model), label, 10.0, args.duration, seeds, f"eval {label}"),
               train_seconds=seconds, train_steps=args.tracks_train_steps)
    plot(rows, args.out)
    print_comparisons(comparisons(rows))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
