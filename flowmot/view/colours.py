"""Colours of ``flowmot view``: one per track id, and the scan's values on a colour map.

Shared by the Rerun recording (:mod:`flowmot.view.record`) and the bird's-eye picture
(:mod:`flowmot.view.picture`), so both paint the same thing the same way.
"""

from __future__ import annotations

import functools

import numpy as np

_NO_VALUE_RGB = (110, 110, 110)
#: Colour ranges of the scan's values (``--colour``) [m, reflectance, label, m].
_VALUE_RANGES = {"height": (-2.5, 1.5), "intensity": (0.0, 1.0), "ground": (0.0, 1.0),
                 "flow": (0.0, 2.0)}


@functools.lru_cache(maxsize=4096)
def track_rgb(track_id: int) -> tuple[int, int, int]:
    """A track id's colour as 8-bit RGB: :func:`flowmot.viz.track_colour`, the colour the
    bird's-eye pictures give the same id, so it is the same in every frame and picture."""
    from flowmot.viz import track_colour

    return tuple(int(round(255 * c)) for c in track_colour(track_id))  # type: ignore[return-value]


def value_rgb(values: np.ndarray, colour: str) -> np.ndarray:
    """``(N, 3)`` uint8 colours of scan values (turbo over the mode's range; NaN grey)."""
    from matplotlib import colormaps

    lo, hi = _VALUE_RANGES[colour]
    values = np.asarray(values, np.float64)
    rgb = np.empty((len(values), 3), np.uint8)
    ok = np.isfinite(values)
    scaled = np.clip((values[ok] - lo) / (hi - lo), 0.0, 1.0)
    if colour == "ground":  # two classes: ground brown, the rest light blue
        rgb[ok] = np.where(scaled[:, None] > 0.5, [150, 110, 70], [120, 190, 255])
    else:
        rgb[ok] = (255 * colormaps["turbo"](scaled)[:, :3]).astype(np.uint8)
    rgb[~ok] = _NO_VALUE_RGB
    return rgb
