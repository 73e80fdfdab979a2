"""Which evaluation protocol to follow: AB3DMOT's script exactly (the default), or corrected.

Every published sAMOTA in 3D MOT comes from AB3DMOT's ``scripts/KITTI/evaluate.py``,
artefacts included, so that is what :class:`Protocol` gives by default. Each
artefact is one field with two values, the script's first:

==================  ===========  =============================================================
field               values       what the first value (the script's) does
==================  ===========  =============================================================
``score_average``   script/once  each pass re-averages the previous pass's per-track averages
                                 (a plain left-to-right float sum, then ``/ n``), so a track can
                                 fall one float step below a threshold equal to its own score;
                                 ``once``: each track's mean computed once and reused
``iou_frame``       camera/lidar 3D IoU of the boxes as written (rectified camera frame: BEV
                                 polygon in x-z, height along y); ``lidar``: after conversion
                                 to the LiDAR frame with the sequence's calibration
``sweep_state``     script/fresh a tracker box matched in any earlier pass is never ignorable
                                 again (the never-reset ``valid`` flag); the best threshold is
                                 the first with MOTA strictly above all earlier ones and above
                                 0 (else "keep everything"), its counts from one more pass;
                                 ``fresh``: every pass from scratch, the first highest MOTA
``frame_set``       sequence/kept with kept frames (5 Hz runs), every frame of the sequence is a
                                 frame (FAR's denominator; result rows there are scored against
                                 no ground truth), ground truth only from the kept frames;
                                 ``kept``: only the kept frames exist
==================  ===========  =============================================================

``Protocol.preset("script")`` is the default, ``Protocol.preset("corrected")``
takes the second value of every field. ``docs/evaluation.md`` gives each
difference's size on real data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from flowmot.errors import InputError

#: field -> its valid values, the script's first
CHOICES: dict[str, tuple[str, str]] = {
    "score_average": ("script", "once"),
    "iou_frame": ("camera", "lidar"),
    "sweep_state": ("script", "fresh"),
    "frame_set": ("sequence", "kept"),
}
PRESETS = ("script", "corrected")


def check_choice(option: str, value: str, valid: tuple[str, ...]) -> str:
    """``value`` if it is one of ``valid``, else an :class:`InputError` naming them all."""
    if value not in valid:
        raise InputError(f"{option} must be one of {', '.join(valid)} (got {value!r})")
    return value


@dataclass(frozen=True)
class Protocol:
    """The evaluation protocol: one field per artefact of AB3DMOT's script (module doc)."""

    score_average: str = "script"
    iou_frame: str = "camera"
    sweep_state: str = "script"
    frame_set: str = "sequence"

    def __post_init__(self) -> None:
        for f in fields(self):
            check_choice("--" + f.name.replace("_", "-"), getattr(self, f.name), CHOICES[f.name])

    @classmethod
    def preset(cls, name: str = "script", **overrides: str | None) -> Protocol:
        """``"script"`` (AB3DMOT's script) or ``"corrected"``, then any non-None overrides."""
        check_choice("--protocol", name, PRESETS)
        index = PRESETS.index(name)
        base = cls(**{key: values[index] for key, values in CHOICES.items()})
        return replace(base, **{k: v for k, v in overrides.items() if v is not None})

    @property
    def name(self) -> str:
        """``script``, ``corrected`` or ``mixed``."""
        for index, preset in enumerate(PRESETS):
            if all(getattr(self, k) == v[index] for k, v in CHOICES.items()):
                return preset
        return "mixed"

    def to_dict(self) -> dict[str, str]:
        """The JSON form (recorded with every evaluation)."""
        return {"name": self.name, **asdict(self)}


SCRIPT = Protocol()
CORRECTED = Protocol.preset("corrected")
