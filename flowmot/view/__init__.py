"""``flowmot view``: a run in 3D, frame by frame, as a Rerun recording (``.rrd``).

:mod:`flowmot.view.scene` reads and checks what is shown (no Rerun needed);
:mod:`flowmot.view.record` logs it with ``rerun-sdk`` (the optional ``viz`` extra),
imported only when a recording is made. See ``docs/viewer.md``.
"""

from __future__ import annotations

from flowmot.errors import InputError
from flowmot.view.scene import (
    COLOUR_MODES,
    BoxSet,
    Scene,
    ViewFrame,
    ViewOptions,
    open_scene,
    parse_frame_range,
    scene_frames,
)

#: The install command named when rerun-sdk is missing.
INSTALL_HINT = 'pip install -e ".[viz]"'


def require_rerun() -> None:
    """Raise a one-line :class:`InputError` with the install command if rerun is missing."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        raise InputError(f"the viewer needs rerun-sdk, which is not installed: {INSTALL_HINT} "
                         "(or pip install rerun-sdk)") from None


__all__ = ["COLOUR_MODES", "INSTALL_HINT", "BoxSet", "Scene", "ViewFrame", "ViewOptions",
           "open_scene", "parse_frame_range", "require_rerun", "scene_frames"]
