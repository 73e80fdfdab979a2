"""The studies' steps — simulate, track, evaluate — as library calls.

The studies (demo, sweep, results) call the same functions as the CLI:
:func:`flowmot.datasets.simulate_dataset`, :func:`flowmot.pipeline.track_root` and
:func:`flowmot.evaluate.kitti_eval.evaluate_kitti`, with the CLI's defaults, so a study
writes exactly the files the commands would and never goes through ``flowmot.cli``.
"""

from __future__ import annotations

import functools
import json
import shlex
import shutil
from collections.abc import Sequence
from pathlib import Path

#: Metrics copied from ``evaluate --json`` into study tables, in the paper's order.
METRIC_KEYS = ("sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG")


def simulation_command(settings, detector: str | None = None) -> str:
    """The ``flowmot simulate`` command that makes ``settings``, as its README records it.

    Same text as the CLI's (``--out ROOT``, every flag shaping the output, in a fixed
    order), so a root simulated by a study is byte-identical to one from the command.
    ``detector`` is the ``--detector`` value as given (default: ``settings.detector``).
    """
    flags = [("--out", "ROOT"), ("--env", settings.env), ("--sequences", settings.sequences),
             ("--frames", settings.frames), ("--hz", settings.hz),
             ("--speed-scale", settings.speed_scale), ("--lidar", settings.lidar),
             ("--detector", settings.detector if detector is None else detector),
             ("--seed", settings.seed),
             ("--val-fraction", settings.val_fraction)]
    flags += [(f"--{key.replace('_', '-')}", settings.env_config[key])
              for key in ("ego_speed", "parked_density") if key in settings.env_config]
    return "flowmot simulate " + " ".join(f"{k} {shlex.quote(str(v))}" for k, v in flags)


def simulate(root: Path, *, env: str = "highway", sequences: int = 4, frames: int = 100,
             hz: float = 10.0, speed_scale: float = 1.0, lidar: str = "hdl64e",
             detector: str | None = None, seed: int = 0,
             val_fraction: float = 0.5) -> Path:
    """Simulate a KITTI-layout root (as ``flowmot simulate``); finished sequences are kept.

    ``detector``: a preset or a fit-detector model file (default: the CLI's default).
    """
    from flowmot.datasets import SimulationSettings, simulate_dataset
    from flowmot.detector import DEFAULT_DETECTOR, pin_model_file

    detector = DEFAULT_DETECTOR if detector is None else detector
    settings = SimulationSettings(
        env=env, sequences=int(sequences), frames=int(frames), hz=float(hz),
        speed_scale=float(speed_scale), lidar=lidar, detector=pin_model_file(detector),
        seed=int(seed), val_fraction=float(val_fraction))
    simulate_dataset(root, settings, command=simulation_command(settings, detector),
                     show_progress=False)
    return root


def evaluate(data: Path, results: Path, json_path: Path, *, split: str = "all",
             category: str = "Car", iou: float = 0.25) -> dict:
    """Evaluate ``results`` (as ``flowmot evaluate --json``): summary and PNG under
    ``results/eval``, the numbers in ``json_path``; returns the category's metrics dict.

    Raises:
        InputError: the results could not be evaluated (no category scored).
    """
    from flowmot.errors import InputError
    from flowmot.evaluate import report
    from flowmot.evaluate.kitti_eval import evaluate_kitti
    from flowmot.evaluate.metrics import STATUS_OK

    done = evaluate_kitti(data, results, split=split, categories=[category],
                          iou_threshold=iou, progress=False)
    evaluated = done.results
    tag = f"3d_iou{evaluated[0].iou_threshold:g}"
    out = Path(results) / "eval"
    report.write_text(out / f"summary_{tag}.txt", report.format_summary(evaluated, done.notes))
    report.plot_curves(out / f"curves_{tag}.png", evaluated)
    report.write_json(json_path, evaluated)
    if not any(r.status == STATUS_OK for r in evaluated):
        reasons = "; ".join(f"{r.category}: {r.status}" for r in evaluated)
        raise InputError(f"the results could not be evaluated ({reasons})", results)
    return json.loads(Path(json_path).read_text())[category]


def track_and_evaluate(
    data: Path,
    results: Path,
    tracker: str,
    flow: str,
    hz: float,
    split: str = "all",
    category: str = "Car",
    iou: float = 0.25,
    drop_frames: Sequence[int] = (),
    cache: Path | None = None,
) -> dict:
    """Track then evaluate one configuration; returns the category's metrics dict.

    ``cache``: the flow cache folder (default ``data/cache/scene_flow``); roots with the
    same scans (e.g. one simulation with two detector presets) can share one, since
    entries are keyed by the estimator and a digest of the clouds.

    Finished steps are reused: a results folder with ``run.json`` is not tracked again
    (unless made with another estimator or checkpoint), a metrics file not recomputed.
    """
    from flowmot.pipeline import TrackConfig, track_root

    metrics_path = results / f"metrics_iou{iou:g}.json"
    if results_are_stale(results, tracker, flow):
        shutil.rmtree(results, ignore_errors=True)  # our own results folder, made by a past run
    if not (results / "run.json").exists():
        config = TrackConfig(tracker=tracker, flow=flow, category=category, hz=float(hz),
                             drop_frames=tuple(drop_frames), split=split, progress=False,
                             cache=cache)
        track_root(data, results, config)
    if not metrics_path.exists():
        return evaluate(data, results, metrics_path, split=split, category=category, iou=iou)
    return json.loads(metrics_path.read_text())[category]


def results_are_stale(results: Path, tracker: str, flow: str) -> bool:
    """Whether a finished results folder was made with another flow estimator or checkpoint.

    The folder's ``run.json`` records the estimator's cache key (which names the
    checkpoint's content hash), so a study re-run after the shipped checkpoint
    changed recomputes FlowMOT's cells instead of reusing old ones.
    """
    from flowmot.flow.estimators import ESTIMATORS
    from flowmot.track import TRACKERS

    run = results / "run.json"
    if not run.exists() or not TRACKERS.entry(tracker).uses_flow \
            or ESTIMATORS.entry(flow).per_pair:
        return False
    recorded = json.loads(run.read_text()).get("resolved", {}).get("flow_cache_key")
    if recorded is None:
        return False
    return current_cache_key(flow) != recorded


@functools.cache
def current_cache_key(flow: str) -> str:
    """The cache key a freshly made estimator ``flow`` has (built once per process: a
    learned estimator loads its whole checkpoint to hash it)."""
    from flowmot.flow.estimators import make_estimator

    return make_estimator(flow).cache_key
