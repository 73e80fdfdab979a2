"""Simulated 3D object detectors: ground-truth boxes -> scored detections, and their statistics.

Presets live in :data:`DETECTORS` (a :class:`flowmot.registry.Registry`); an entry's
capabilities say whether it keeps per-track state (``stateful``) and whether it can replay
on labels alone, without LiDAR points (``replays_labels``). A ``--detector`` value is a
preset name or the path of a model JSON written by ``flowmot fit-detector``::

    from flowmot.detector import make_detector
    det = make_detector("pointrcnn-kitti", seed=0)       # the default: stateful
    det = make_detector("my_model.json", seed=0)         # a fitted model
    det = make_detector("pointrcnn-iid", seed=0)         # the i.i.d. model, for comparison
    dets = det.detect(GroundTruthFrame(boxes, categories, track_ids, num_points, ...))

Modules: :mod:`.frame` (what a detector is given), :mod:`.iid` (per-frame independent
errors), :mod:`.stateful` and :mod:`.model` (the stateful model and its JSON), :mod:`.stats`
(``detector-stats``), :mod:`.fit` (``fit-detector``), :mod:`.data` (``flowmot detect`` on a
root's labels, and the label and detection files).
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path
from typing import Any

from flowmot.detector.frame import GroundTruthFrame
from flowmot.detector.iid import (
    DETECTED_CATEGORIES,
    FP_SIZES,
    PRESETS,
    DetectorPreset,
    SimDetections,
    SimulatedDetector,
)
from flowmot.detector.model import DetectorModel, read_model
from flowmot.detector.stateful import StatefulDetector
from flowmot.errors import InputError
from flowmot.registry import Registry

DEFAULT_DETECTOR = "pointrcnn-kitti"
_PRESET_DIR = Path(__file__).with_name("presets")

DETECTORS: Registry[Any] = Registry("detector preset", stateful=False, replays_labels=False)


@cache
def _bundled(name: str) -> DetectorModel:
    return read_model(_PRESET_DIR / f"{name}.json")


DETECTORS.register(
    "pointrcnn-kitti", lambda seed=0: StatefulDetector(_bundled("pointrcnn-kitti"), seed),
    summary="stateful: AR(1) box errors, Markov misses, ghost FPs; fitted to PointRCNN on "
            "KITTI (docs/detector.md)", stateful=True, replays_labels=True)
for _name in PRESETS:
    DETECTORS.register(_name, lambda seed=0, _n=_name: SimulatedDetector(PRESETS[_n], seed),
                       summary=f"i.i.d. per-frame errors ({_name})")


PIN = "#sha256="


def is_model_file(spec: str) -> bool:
    """Whether a ``--detector`` value names a model JSON file rather than a preset."""
    return spec.partition(PIN)[0].endswith(".json")


def pin_model_file(spec: str) -> str:
    """``model.json`` -> ``model.json#sha256=<digest>`` (presets unchanged).

    ``simulate`` records the pinned value in the dataset's settings, so a re-run after the
    file changed is refused as "other settings" instead of mixing two models in one root,
    and a worker that finds another file there fails (:func:`_read_pinned`).
    """
    if not is_model_file(spec):
        return spec
    path = spec.partition(PIN)[0]
    read_model(path)  # a bad file fails here, naming the key
    return f"{path}{PIN}{hashlib.sha256(Path(path).read_bytes()).hexdigest()}"


def _read_pinned(spec: str) -> DetectorModel:
    path, _, digest = spec.partition(PIN)
    model = read_model(path)
    if digest and hashlib.sha256(Path(path).read_bytes()).hexdigest() != digest:
        raise InputError("detector model changed since this dataset was started (sha256 "
                         f"differs from {digest[:12]}...); restore it or pick another --out",
                         path)
    return model


def detector_model(spec: str) -> DetectorModel | None:
    """The stateful model a ``--detector`` value stands for (None for i.i.d. presets).

    Raises:
        InputError: unknown preset, or a model file that is missing, invalid or changed.
    """
    if is_model_file(spec):
        return _read_pinned(spec)
    entry = DETECTORS.entry(spec)
    return _bundled(spec) if entry.stateful else None


def detector_name(spec: str) -> str:
    """The name detections are filed under (``detection/<name>_<Category>_<split>``)."""
    return _read_pinned(spec).name if is_model_file(spec) else spec


def make_detector(spec: str | DetectorModel, seed: int = 0
                  ) -> StatefulDetector | SimulatedDetector:
    """A detector from a preset name, a model JSON path or a :class:`DetectorModel`, seeded."""
    if isinstance(spec, DetectorModel):
        return StatefulDetector(spec, seed)
    if is_model_file(spec):
        return StatefulDetector(_read_pinned(spec), seed)
    return DETECTORS.create(spec, seed=seed)


__all__ = [
    "DEFAULT_DETECTOR",
    "DETECTED_CATEGORIES",
    "DETECTORS",
    "FP_SIZES",
    "PRESETS",
    "DetectorModel",
    "DetectorPreset",
    "GroundTruthFrame",
    "SimDetections",
    "SimulatedDetector",
    "StatefulDetector",
    "detector_model",
    "detector_name",
    "is_model_file",
    "make_detector",
    "pin_model_file",
]
