"""The closed-loop study's significance tests against hand-computed references.

Fisher's exact test is checked against a brute-force sum over the hypergeometric tables
with the same margins; the exact McNemar test against the binomial sum of the discordant
episodes; the pairing rule on a small table of rows.
"""

from __future__ import annotations

import importlib.util
from math import comb
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "rl_closed_loop.py"
SPEC = importlib.util.spec_from_file_location("rl_closed_loop", PATH)
study = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(study)


def _fisher_brute(k_a: int, k_b: int, n: int) -> float:
    """Two-sided Fisher p: every table with the margins at most as likely as the seen one."""
    total = k_a + k_b

    def prob(x):
        return comb(n, x) * comb(n, total - x) / comb(2 * n, total)

    seen = prob(k_a)
    return sum(prob(x) for x in range(max(0, total - n), min(n, total) + 1)
               if prob(x) <= seen * (1 + 1e-9))


def _row(policy, obs, hz, crashes=None, n=10, **summary):
    row = {"policy": policy, "observation": obs, "hz": hz, "episodes": n, **summary}
    if crashes is not None:
        row["crash_mean"] = crashes / n
    return row


@pytest.mark.parametrize("k_a, k_b", [(5, 8), (10, 8), (4, 6), (2, 8), (0, 0)])
def test_fisher_on_crash_counts_matches_the_brute_force_sum(k_a, k_b):
    p = study.unpaired_p("crash", _row("a", "truth", 10.0, k_a), _row("b", "truth", 10.0, k_b))
    assert p == pytest.approx(_fisher_brute(k_a, k_b, 10), rel=1e-9)


def test_five_of_ten_against_eight_of_ten_is_not_significant():
    p = study.unpaired_p("crash", _row("a", "truth", 10.0, 5), _row("b", "truth", 10.0, 8))
    assert p == pytest.approx(0.3498, abs=1e-4)


def test_exact_mcnemar_counts_only_the_discordant_episodes():
    a = [1, 1, 1, 1, 0, 0, 1, 1, 0, 1]
    b = [0, 0, 0, 1, 0, 0, 1, 1, 1, 1]  # 3 episodes crash only in a, 1 only in b
    expected = 2 * sum(comb(4, k) for k in range(0, 2)) / 2**4  # two-sided, 4 discordant
    assert study.paired_p("crash", a, b) == pytest.approx(expected)
    assert study.paired_p("crash", a, a) == 1.0
    assert study.paired_p("reward", [0.5] * 10, [0.5] * 10) == 1.0


def test_rows_are_compared_with_idle_and_with_truth_at_their_rate():
    rows = [_row("IDLE", "truth", 10.0, 8), _row("PPO(truth, 20)", "truth", 10.0, 5),
            _row("PPO(truth, 20)", "tracks FlowMOT", 10.0, 5),
            _row("PPO(truth, 20)", "truth", 5.0, 4),
            _row("PPO(truth, 20)", "tracks FlowMOT", 5.0, 6)]
    pairs = {(t["row"], t["against"]) for t in study.comparisons(rows)}
    name = study._row_name
    assert (name(rows[2]), name(rows[1])) in pairs and (name(rows[4]), name(rows[3])) in pairs
    assert (name(rows[4]), name(rows[1])) not in pairs  # never across rates
    assert sum(against == name(rows[0]) for _, against in pairs) == 4
    assert all(t["test"] == "unpaired" for t in study.comparisons(rows))
