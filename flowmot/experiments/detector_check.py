"""Does a simulated detector *track* like the one it imitates? (``flowmot detector-check``)

Replays a detector on a label root (no scans), tracks every replay with AB3DMOT and with
FlowMOT on its constant-velocity fallback (no scans, so only the detector differs from a
run on the real detections), evaluates with AB3DMOT's script and puts the figures beside
those of the real PointRCNN detections on KITTI's ten training sequences
(:data:`flowmot.detector.reference.TRACKING_REFERENCE`), as mean and spread over seeds.

The targets (docs/detector.md): per cell and tracker sAMOTA within 2 points and MOTA within
3 of the real values, FRAG within a factor 1.5, FP within 25 %, and FlowMOT minus AB3DMOT
sAMOTA of the real sign.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowmot.detector import DEFAULT_DETECTOR, DetectorModel
from flowmot.detector.data import replay_root, root_subset
from flowmot.detector.reference import TRACKING_REFERENCE
from flowmot.errors import InputError
from flowmot.evaluate import evaluate_kitti
from flowmot.pipeline import TrackConfig, track_root

#: (class, IoU threshold) cells of the check, as the real detections were measured.
CELLS: tuple[tuple[str, float], ...] = tuple(TRACKING_REFERENCE)
TRACKERS_CHECKED = ("ab3dmot", "flowmot")
#: The pair the check differences (FlowMOT minus AB3DMOT sAMOTA): table keys, not behaviour.
BASELINE, COMPARED = TRACKERS_CHECKED
METRICS = ("sAMOTA", "MOTA", "FRAG", "IDS", "FP", "FN")
PERCENT = ("sAMOTA", "MOTA")  # the evaluator gives fractions; the tables say per cent
# FlowMOT without scans never asks for flow; "zero" keeps the network unloaded.
_NO_SCAN_FLOW = "zero"


@dataclass(frozen=True)
class CheckConfig:
    """What the check replays and scores.

    Attributes:
        detector: a preset name, a model JSON path, or a model.
        seeds: one replay per seed; the table gives mean and spread.
        categories: classes tracked (their cells of :data:`CELLS`).
        split: the label root's split replayed (``all``: every label file).
    """

    detector: str | DetectorModel = DEFAULT_DETECTOR
    seeds: tuple[int, ...] = (0, 1, 2)
    categories: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")
    split: str = "all"

    @property
    def cells(self) -> list[tuple[str, float]]:
        return [cell for cell in CELLS if cell[0] in self.categories]


#: per seed: (class, IoU, tracker) -> metric -> value
SeedResult = dict[tuple[str, float, str], dict[str, float]]


@contextmanager
def _work_folder(work: str | Path | None) -> Iterator[Path]:
    if work is not None:
        Path(work).mkdir(parents=True, exist_ok=True)
        yield Path(work)
        return
    with tempfile.TemporaryDirectory(prefix="detector-check-") as folder:
        yield Path(folder)


def tracking_root(labels: str | Path, work: Path) -> Path:
    """A KITTI-layout root in ``work`` whose ``training/label_02`` and ``calib`` link to the
    label root's (bare or ours), so replays and results never touch the label root."""
    labels = Path(labels).resolve()
    subset = root_subset(labels)
    root = work / "root"
    (root / "training").mkdir(parents=True, exist_ok=True)
    for name in ("label_02", "calib"):
        link = root / "training" / name
        if not link.is_symlink():
            os.symlink(labels / subset / name, link)
    return root


def check_seed(root: Path, config: CheckConfig, seed: int, work: Path,
               progress: bool = False) -> SeedResult:
    """Replay with ``seed``, track each class with both trackers, evaluate every cell."""
    name = f"check{seed}"
    replay_root(root, config.detector, name, config.split, root, seed=seed, progress=progress)
    out: SeedResult = {}
    for category in config.categories:
        for tracker in TRACKERS_CHECKED:
            results = work / "results" / f"seed{seed}" / f"{tracker}_{category}"
            track_root(root, results, TrackConfig(
                tracker=tracker, flow=_NO_SCAN_FLOW, category=category, split=config.split,
                detections=f"{name}_{category}_{config.split}", use_cache=False,
                progress=False, allow_missing_lidar=True))
            for cat, iou in config.cells:
                if cat != category:
                    continue
                evaluation = evaluate_kitti(root, results, split=config.split,
                                            categories=(category,), iou_threshold=iou,
                                            with_hota=False, progress=False)
                entry = evaluation.results[0].to_dict()
                out[(category, iou, tracker)] = {
                    k: float(entry.get(k, np.nan)) * (100.0 if k in PERCENT else 1.0)
                    for k in METRICS}
    return out


def detector_check(labels: str | Path, config: CheckConfig, work: str | Path | None = None,
                   progress: bool = True) -> list[SeedResult]:
    """The check's per-seed results (``work`` keeps the replays and results; default a
    temporary folder removed afterwards)."""
    from tqdm import tqdm

    if not config.seeds:
        raise InputError("--seeds: give at least one seed")
    with _work_folder(work) as folder:
        root = tracking_root(labels, folder)
        return [check_seed(root, config, seed, folder)
                for seed in tqdm(config.seeds, desc="detector-check", unit="seed",
                                 disable=not progress)]


def summary(per_seed: list[SeedResult]) -> dict[tuple[str, float, str], dict[str, tuple]]:
    """(class, IoU, tracker) -> metric -> (mean, std over seeds); tracker ``"diff"`` holds
    FlowMOT minus AB3DMOT sAMOTA."""
    keys = per_seed[0].keys()
    out = {key: {m: (float(np.mean([r[key][m] for r in per_seed])),
                     float(np.std([r[key][m] for r in per_seed]))) for m in METRICS}
           for key in keys}
    for category, iou, tracker in list(keys):
        if tracker == BASELINE and (category, iou, COMPARED) in out:
            diffs = [r[(category, iou, COMPARED)]["sAMOTA"] - r[(category, iou, BASELINE)]
                     ["sAMOTA"] for r in per_seed]
            out[(category, iou, "diff")] = {"sAMOTA": (float(np.mean(diffs)),
                                                       float(np.std(diffs)))}
    return out


def within_target(metric: str, value: float, real: float | None) -> bool | None:
    """Whether a replayed figure meets its target against the real one (None: no target)."""
    if real is None or not np.isfinite(value):
        return None
    if metric == "sAMOTA":
        return abs(value - real) <= 2.0
    if metric == "MOTA":
        return abs(value - real) <= 3.0
    if metric == "FRAG":
        return max(value, 1.0) / max(real, 1.0) <= 1.5 and max(real, 1.0) / max(value, 1.0) <= 1.5
    if metric == "FP":
        return abs(value - real) <= 0.25 * max(real, 1.0)
    return None


def real_difference(category: str, iou: float) -> float:
    """FlowMOT minus AB3DMOT sAMOTA with the real detections."""
    cell = TRACKING_REFERENCE[(category, iou)]
    return float(cell[COMPARED]["sAMOTA"] - cell[BASELINE]["sAMOTA"])


def format_check(per_seed: list[SeedResult], name: str) -> str:
    """The table of the check beside the real detections' values, targets marked."""
    s = summary(per_seed)
    lines = [f"{name}, {len(per_seed)} seed(s): mean ± std (real PointRCNN); ✗ misses its "
             "target", f"{'cell':<18} {'tracker':<8} " + " ".join(f"{m:>22}" for m in METRICS)]
    met = total = 0
    for category, iou in [(c, i) for c, i, t in s if t == BASELINE]:
        for tracker in TRACKERS_CHECKED:
            real = TRACKING_REFERENCE[(category, iou)][tracker]
            cells = []
            for metric in METRICS:
                mean, std = s[(category, iou, tracker)][metric]
                ok = within_target(metric, mean, real[metric])
                met, total = met + bool(ok), total + (ok is not None)
                ref = "–" if real[metric] is None else f"{real[metric]:g}"
                cells.append(f"{mean:7.2f}±{std:<5.2f}({ref}){'' if ok in (None, True) else '✗'}")
            lines.append(f"{category + ' ' + str(iou):<18} {tracker:<8} "
                         + " ".join(f"{c:>22}" for c in cells))
        mean, std = s[(category, iou, "diff")]["sAMOTA"]
        real = real_difference(category, iou)
        ok = np.sign(mean) == np.sign(real)
        met, total = met + bool(ok), total + 1
        lines.append(f"{'':<18} {'F - A':<8} sAMOTA {mean:+.2f} ± {std:.2f} (real {real:+.2f})"
                     f"{'' if ok else ' ✗ sign'}")
    lines.append(f"targets met: {met} of {total}")
    return "\n".join(lines) + "\n"
