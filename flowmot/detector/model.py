"""Parameters of the stateful detector model, and their JSON file (``fit-detector`` writes it).

One :class:`CategoryModel` per detected category (Car, Pedestrian, Cyclist), units in
brackets. The file is ``{"format": "flowmot-detector-1", "name": ..., "categories":
{"Car": {...}, ...}}``; :func:`model_from_dict` checks every key and range and names the
offending key in a one-line error.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from flowmot.errors import InputError
from flowmot.io import atomic_write_json

FORMAT = "flowmot-detector-1"
CATEGORIES = ("Car", "Pedestrian", "Cyclist")
# Range bins [m] of the reference statistics (BEV distance of the box centre).
RANGE_EDGES = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 70.0, math.inf)
N_RANGE = len(RANGE_EDGES) - 1
N_OCCLUSION = 4  # KITTI occluded 0-3
N_TRUNCATION = 3  # KITTI truncated 0-2


@dataclass(frozen=True)
class CategoryModel:
    """How a detector errs on one category.

    Attributes:
        logit_range: detection log-odds per range bin (:data:`RANGE_EDGES`) [].
        logit_occlusion: added log-odds per KITTI occlusion level 0-3 (level 0 is 0) [].
        logit_truncation: added log-odds per truncation level 0-2 (level 0 is 0) [].
        miss_stickiness: (rho at m = 0, rho at m = 1) of the two-state miss chain, rho
            linear in the stationary miss rate m between them: P(miss | missed before) =
            m + rho (1 - m), P(miss | found before) = m (1 - rho), so the miss rate stays m,
            runs lengthen with rho, and poorly visible objects can have stickier misses [0, 1).
        sigma_radial, sigma_lateral: box-centre error std along and across the line of
            sight, per range bin [m].
        phi_radial, phi_lateral: lag-1 correlation of the AR(1) centre errors [0, 1).
        size_bias_std: std of a per-track relative bias of l, w, h [].
        size_noise_std: std of the AR(1) relative size noise []; phi_size its lag-1 [0, 1).
        z_std: [m]; yaw_std: [rad]; flip_prob: probability of a pi yaw flip per frame [].
        fp_transient_rate: one-frame false positives per frame [].
        ghost_birth_rate: new persistent false positives ("ghosts") per frame [].
        ghost_survival: probability a ghost lives on to the next frame [0, 1).
        ghost_jitter: per-frame std of a ghost's centre [m].
        fp_range: (near, far) distance band of false positives [m].
        score_tp, score_fp: (mean, std) of true- and false-positive scores.
        yaw_phi: lag-1 correlation of the AR(1) heading error (0: independent per frame) [0, 1).
        flip_stickiness: rho of the per-track two-state flip chain (flip rate stays
            ``flip_prob``; 0: independent flips) [0, 1).
        tail_share: share of frames a track spends in a poor-fit regime whose centre, z and
            heading errors are ``tail_scale`` times larger; the other frames' errors shrink so
            the overall variance is unchanged (``tail_share * tail_scale**2 < 1``) [0, 0.5].
        tail_scale: error scale of the poor-fit regime [1, 10].
        tail_stickiness: rho of the regime's two-state chain [0, 1).
        slow_share: share of the centre-error variance in a slow AR(1) component of lag-1
            ``phi_slow`` (long memory a Kalman filter cannot average away) [0, 1).
        phi_slow: lag-1 correlation of the slow component [0, 1).
        ghost_confident_share: share of ghosts scored like true positives (``score_tp``),
            the confident false positives that survive tracking [0, 1].
        score_track_share: share of the TP score variance that is a per-track constant (a
            track scores high or low all its life, so a tracker's mean score ranks whole
            tracks) [0, 1).
        score_miss_slope: shift of the TP score per unit of the object's stationary miss
            rate (negative: objects that are hard to see score low); ``score_tp[0]`` is then
            the mean score at miss rate 0 [-100, 100].
        shift_limit: the largest centre error along the box's length and width, as a
            share of its half length and half width (a refined box stays on its object's
            points, so its IoU with the object rarely falls below the matching threshold);
            10 is no limit [0.1, 10].
        logit_track_std: std of a per-track offset of the detection log-odds, drawn once
            per track (some objects are hard to see all their life: their misses gather on
            them instead of interrupting every track) [0, 10].
        score_confident: (mean, std) of the confident ghosts' scores (they score like
            poorly seen objects, below most true positives).
        score_poor_fit: shift of a TP's score while its track is in the poor-fit regime
            (negative: a badly fitted box scores low, as a detector's confidence follows
            its box's fit) [-100, 100].
    """

    logit_range: tuple[float, ...]
    logit_occlusion: tuple[float, ...]
    logit_truncation: tuple[float, ...]
    miss_stickiness: tuple[float, float]
    sigma_radial: tuple[float, ...]
    sigma_lateral: tuple[float, ...]
    phi_radial: float
    phi_lateral: float
    size_bias_std: float
    size_noise_std: float
    phi_size: float
    z_std: float
    yaw_std: float
    flip_prob: float
    fp_transient_rate: float
    ghost_birth_rate: float
    ghost_survival: float
    ghost_jitter: float
    fp_range: tuple[float, float]
    score_tp: tuple[float, float]
    score_fp: tuple[float, float]
    yaw_phi: float = 0.0
    flip_stickiness: float = 0.0
    tail_share: float = 0.0
    tail_scale: float = 1.0
    tail_stickiness: float = 0.0
    slow_share: float = 0.0
    phi_slow: float = 0.0
    ghost_confident_share: float = 0.0
    score_track_share: float = 0.0
    score_miss_slope: float = 0.0
    shift_limit: float = 10.0
    logit_track_std: float = 0.0
    score_confident: tuple[float, float] = (0.0, 1.0)
    score_poor_fit: float = 0.0

    @property
    def good_fit_scale(self) -> float:
        """Error scale outside the poor-fit regime (keeps the overall variance)."""
        return math.sqrt((1.0 - self.tail_share * self.tail_scale**2) / (1.0 - self.tail_share))


# key -> (length or None for a scalar, low, high, high inclusive)
_BOUNDS: dict[str, tuple[int | None, float, float, bool]] = {
    "logit_range": (N_RANGE, -30.0, 30.0, True),
    "logit_occlusion": (N_OCCLUSION, -30.0, 30.0, True),
    "logit_truncation": (N_TRUNCATION, -30.0, 30.0, True),
    "miss_stickiness": (2, 0.0, 1.0, False),
    "sigma_radial": (N_RANGE, 0.0, 10.0, True),
    "sigma_lateral": (N_RANGE, 0.0, 10.0, True),
    "phi_radial": (None, 0.0, 1.0, False),
    "phi_lateral": (None, 0.0, 1.0, False),
    "size_bias_std": (None, 0.0, 0.5, True),
    "size_noise_std": (None, 0.0, 0.5, True),
    "phi_size": (None, 0.0, 1.0, False),
    "z_std": (None, 0.0, 5.0, True),
    "yaw_std": (None, 0.0, math.pi, True),
    "flip_prob": (None, 0.0, 1.0, True),
    "fp_transient_rate": (None, 0.0, 100.0, True),
    "ghost_birth_rate": (None, 0.0, 100.0, True),
    "ghost_survival": (None, 0.0, 1.0, False),
    "ghost_jitter": (None, 0.0, 5.0, True),
    "fp_range": (2, 0.0, 500.0, True),
    "score_tp": (2, -1e6, 1e6, True),
    "score_fp": (2, -1e6, 1e6, True),
    "yaw_phi": (None, 0.0, 1.0, False),
    "flip_stickiness": (None, 0.0, 1.0, False),
    "tail_share": (None, 0.0, 0.5, True),
    "tail_scale": (None, 1.0, 10.0, True),
    "tail_stickiness": (None, 0.0, 1.0, False),
    "slow_share": (None, 0.0, 1.0, False),
    "phi_slow": (None, 0.0, 1.0, False),
    "ghost_confident_share": (None, 0.0, 1.0, True),
    "score_track_share": (None, 0.0, 1.0, False),
    "score_miss_slope": (None, -100.0, 100.0, True),
    "shift_limit": (None, 0.1, 10.0, True),
    "logit_track_std": (None, 0.0, 10.0, True),
    "score_confident": (2, -1e6, 1e6, True),
    "score_poor_fit": (None, -100.0, 100.0, True),
}
assert set(_BOUNDS) == {f.name for f in fields(CategoryModel)}


@dataclass(frozen=True)
class DetectorModel:
    """A named stateful detector: one :class:`CategoryModel` per detected category."""

    name: str
    categories: dict[str, CategoryModel]

    def as_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "name": self.name,
                "categories": {c: asdict(m) for c, m in self.categories.items()}}


def _expected(key: str) -> str:
    """What a key holds, with its range (for error messages)."""
    length, low, high, closed = _BOUNDS[key]
    shape = "a number" if length is None else f"a list of {length} numbers"
    return f"{shape} in [{low}, {high}{']' if closed else ')'}"


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond float's range
        return False


def _check_value(key: str, value: Any, where: str) -> Any:
    length, low, high, closed = _BOUNDS[key]
    values = value if isinstance(value, list | tuple) else [value]
    if (length is None) != (not isinstance(value, list | tuple)) or (
            length is not None and len(values) != length):
        shape = "a number" if length is None else f"a list of {length} numbers"
        raise InputError(f"key '{where}{key}' must be {shape}, got {value!r:.60}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not _finite(v):
            what = "a finite number" if length is None else "finite numbers"
            raise InputError(f"key '{where}{key}' must be {what}, got {value!r:.60}")
        if v < low or v > high or (v == high and not closed):
            bracket = "]" if closed else ")"
            raise InputError(f"key '{where}{key}' = {value!r} is out of range "
                             f"[{low}, {high}{bracket}")
    return tuple(float(v) for v in values) if length is not None else float(value)


def model_from_dict(data: Any, source: str = "detector model") -> DetectorModel:
    """Validate a parsed model JSON; a missing, unknown or out-of-range key is an InputError."""
    if not isinstance(data, dict):
        raise InputError("not a JSON object", source)
    if data.get("format") != FORMAT:
        raise InputError(f"key 'format' must be {FORMAT!r}, got {data.get('format')!r}", source)
    name = data.get("name")
    if not isinstance(name, str) or not name or any(c in name for c in "/_ \\"):
        raise InputError(f"key 'name' must be a non-empty string without / _ or spaces, "
                         f"got {name!r}", source)
    cats = data.get("categories")
    if not isinstance(cats, dict) or not cats:
        raise InputError("key 'categories' must map Car/Pedestrian/Cyclist to parameters",
                         source)
    out = {}
    for category, params in cats.items():
        if category not in CATEGORIES:
            raise InputError(f"key 'categories.{category}' is not one of {', '.join(CATEGORIES)}",
                             source)
        where = f"categories.{category}."
        if not isinstance(params, dict):
            raise InputError(f"key 'categories.{category}' must be an object", source)
        missing = [k for k in _BOUNDS if k not in params]
        unknown = [k for k in params if k not in _BOUNDS]
        if missing or unknown:
            key = (missing or unknown)[0]
            what = f"missing ({_expected(key)})" if missing else "unknown"
            raise InputError(f"key '{where}{key}' is {what}",
                             source)
        try:
            values = {k: _check_value(k, params[k], where) for k in _BOUNDS}
        except InputError as error:
            raise InputError(error.reason, source) from None
        fp_range = values["fp_range"]
        if fp_range[0] >= fp_range[1]:
            raise InputError(f"key '{where}fp_range' must be (near, far) with near < far, "
                             f"got {list(fp_range)}", source)
        if values["tail_share"] * values["tail_scale"] ** 2 >= 1.0:
            raise InputError(f"keys '{where}tail_share' * '{where}tail_scale'^2 must be < 1, got "
                             f"{values['tail_share']} * {values['tail_scale']}^2", source)
        out[category] = CategoryModel(**values)
    return DetectorModel(name, out)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def read_json_file(path: str | Path, what: str) -> Any:
    """Parse a UTF-8 JSON file strictly: no duplicate keys, NaN or Infinity.

    Raises:
        InputError: unreadable, not UTF-8, invalid JSON or a duplicate key (file named).
    """
    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as error:
        raise InputError(f"cannot read {what} ({error.strerror})", path) from None
    except UnicodeDecodeError:
        raise InputError(f"{what} is not UTF-8 text", path) from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=refuse)
    except json.JSONDecodeError as error:
        raise InputError(f"not valid JSON ({error.msg})", path, error.lineno) from None
    except ValueError as error:  # a duplicate key, NaN, or an integer too long to convert
        raise InputError(f"not valid {what} JSON ({error})", path) from None


def read_model(path: str | Path) -> DetectorModel:
    """Load and validate a model JSON file."""
    return model_from_dict(read_json_file(path, "detector model"), str(path))


def write_model(path: str | Path, model: DetectorModel) -> None:
    """Write a model JSON file atomically (rounded so files diff cleanly)."""
    data = model.as_dict()
    for params in data["categories"].values():
        for key, value in params.items():
            params[key] = ([round(v, 6) for v in value] if isinstance(value, list | tuple)
                           else round(value, 6))
    atomic_write_json(path, data, indent=1)
