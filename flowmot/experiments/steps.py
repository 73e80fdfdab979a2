"""Run the pipeline's sub-commands in-process and collect what they write.

The studies (demo, sweep, results) compose ``simulate``, ``track`` and
``evaluate`` exactly as a user would on the command line, so a study can never
use a code path the CLI does not have.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from collections.abc import Sequence
from pathlib import Path

from flowmot.errors import FlowMOTError

#: Metrics copied from ``evaluate --json`` into study tables, in the paper's order.
METRIC_KEYS = ("sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG")


class StepFailed(FlowMOTError):
    """A sub-command of a study exited with a non-zero status."""


def run_step(argv: Sequence[str], quiet: bool = True) -> str:
    """Run ``flowmot <argv>`` in this process; return what it printed; raise on failure."""
    from flowmot.cli import main

    out, err = io.StringIO(), io.StringIO()
    redirect = contextlib.redirect_stdout(out) if quiet else contextlib.nullcontext()
    with redirect, contextlib.redirect_stderr(err):
        status = main([str(a) for a in argv])
    if status == 130:  # the sub-command saw Ctrl-C: the study is interrupted, not failed
        raise KeyboardInterrupt
    if status != 0:
        reason = err.getvalue().strip().splitlines()
        raise StepFailed(
            f"`flowmot {' '.join(map(str, argv))}` failed: "
            f"{reason[-1] if reason else f'exit {status}'}"
        )
    return out.getvalue()


def simulate(root: Path, **flags) -> Path:
    """``flowmot simulate --out root --<flag> value ...``; skips complete sequences itself."""
    argv = ["simulate", "--out", root]
    for name, value in flags.items():
        argv += [f"--{name.replace('_', '-')}", value]
    run_step(argv)
    return root


def track_and_evaluate(
    data: Path,
    results: Path,
    tracker: str,
    flow: str,
    hz: float,
    split: str = "all",
    category: str = "Car",
    iou: float = 0.25,
    extra_track_args: Sequence[str] = (),
) -> dict:
    """Track then evaluate one configuration; returns the category's metrics dict."""
    metrics_path = results / f"metrics_iou{iou:g}.json"
    if results_are_stale(results, tracker, flow):
        shutil.rmtree(results, ignore_errors=True)  # our own results folder, made by a past run
    if not (results / "run.json").exists():
        run_step(
            [
                "track",
                "--data",
                data,
                "--out",
                results,
                "--split",
                split,
                "--tracker",
                tracker,
                "--flow",
                flow,
                "--category",
                category,
                "--hz",
                f"{hz:g}",
                *extra_track_args,
            ]
        )
    if not metrics_path.exists():
        run_step(
            [
                "evaluate",
                "--data",
                data,
                "--results",
                results,
                "--split",
                split,
                "--category",
                category,
                "--iou",
                f"{iou:g}",
                "--json",
                metrics_path,
            ]
        )
    return json.loads(metrics_path.read_text())[category]


def results_are_stale(results: Path, tracker: str, flow: str) -> bool:
    """Whether a finished results folder was made with another flow estimator or checkpoint.

    The folder's ``run.json`` records the estimator's cache key (which names the
    checkpoint's content hash), so a study re-run after the shipped checkpoint
    changed recomputes FlowMOT's cells instead of reusing old ones.
    """
    run = results / "run.json"
    if not run.exists() or tracker != "flowmot" or flow == "oracle":
        return False
    recorded = json.loads(run.read_text()).get("config", {}).get("flow_cache_key")
    if recorded is None:
        return False
    from flowmot.flow import make_estimator

    return make_estimator(flow).cache_key != recorded
