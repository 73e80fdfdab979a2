"""FlowNet3D checkpoints: what they hold, atomic saving, validated loading, content hash.

A checkpoint is a ``torch.save`` dict:
``{"format": "flowmot.flownet3d", "format_version": 1, "model_config": {...},
"train_config": {...}, "state_dict": {...}, "epoch": completed epochs, "git_commit": str,
"history": [per-epoch dicts], "optimizer": ..., "scheduler": ...}`` (the last two only in
resumable checkpoints). Loading uses ``weights_only=True``: no code runs from the file.
"""

from __future__ import annotations

import hashlib
import subprocess
from io import BytesIO
from pathlib import Path

import torch

from flowmot.errors import InputError
from flowmot.flow.model import FlowNet3D, FlowNet3DConfig
from flowmot.io import atomic_write_bytes

FORMAT = "flowmot.flownet3d"
FORMAT_VERSION = 1
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
#: The default FlowNet3D checkpoint: ego-compensated (it predicts the residual flow after
#: registration), trained on `flowmot simulate` roots spanning the motion space.
SHIPPED = CHECKPOINT_DIR / "flownet3d_ego.pt"
#: Without ego compensation: full flow, trained on highway-speed data only.
UNCOMPENSATED = CHECKPOINT_DIR / "flownet3d_sim.pt"
#: The model trained on `flowmot.flow.synthetic` pairs only (the fine-tune's starting point).
SYNTHETIC = CHECKPOINT_DIR / "flownet3d_synthetic.pt"


def git_commit() -> str:
    """The repository's current commit (with ``-dirty`` if modified), or "unknown"."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev + ("-dirty" if dirty.strip() else "")) if rev else "unknown"


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write ``payload`` (plus format tags) to ``path`` via a temporary file and rename.

    The checkpoint is serialised in memory first: ``torch.save`` into a file on a
    full disk fails with an opaque ``RuntimeError`` (``unexpected pos``), while a
    plain write fails with ``ENOSPC``, which :mod:`flowmot.io` reports as an
    InputError naming the path.
    """
    buffer = BytesIO()
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, **payload}, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: str | Path) -> dict:
    """Load and check a checkpoint; corrupt or foreign files raise ``InputError``."""
    path = Path(path)
    if not path.exists():
        raise InputError("checkpoint not found", path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for corrupt files
        raise InputError(f"not a readable checkpoint ({type(e).__name__}: {e})"[:300],
                         path) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise InputError(f"not a FlowNet3D checkpoint of this project (no format '{FORMAT}')",
                         path)
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise InputError(f"checkpoint format version {ckpt.get('format_version')} "
                         f"is not {FORMAT_VERSION}", path)
    for key in ("model_config", "state_dict"):
        if key not in ckpt:
            raise InputError(f"checkpoint lacks '{key}'", path)
    return ckpt


def model_from_checkpoint(ckpt: dict, path: str | Path | None = None) -> FlowNet3D:
    """Build the model a checkpoint describes and load its weights (strictly)."""
    try:
        cfg = FlowNet3DConfig.from_dict(ckpt["model_config"])
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"checkpoint has an unusable model_config ({e})", path) from None
    model = FlowNet3D(cfg)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as e:
        first = str(e).splitlines()[0][:200]
        raise InputError(f"checkpoint weights do not match the FlowNet3D architecture ({first})",
                         path) from None
    return model


def file_hash(path: str | Path) -> str:
    """SHA-256 of the file's bytes (first 16 hex digits), for cache keys."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def slim_checkpoint(src: str | Path, dst: str | Path) -> None:
    """Copy a checkpoint without optimizer/scheduler state (for shipping; not resumable)."""
    ckpt = load_checkpoint(src)
    ckpt.pop("optimizer", None)
    ckpt.pop("scheduler", None)
    ckpt.pop("format", None)
    ckpt.pop("format_version", None)
    save_checkpoint(dst, ckpt)
