"""Checkpoint files: the callbacks that write them during fit, and the one way to open one."""

from __future__ import annotations

from pathlib import Path

import torch
from lightning.pytorch.callbacks import ModelCheckpoint


def checkpoint_callbacks(ckpt_dir: Path) -> tuple[ModelCheckpoint, ModelCheckpoint]:
    """best-{epoch}-{step}.ckpt (best val/iou) and last.ckpt (rewritten at every validation).

    Lightning's save_last=True rewrites last.ckpt only when a new best is saved, so after the
    best validation it would lag behind the run; a second callback without a monitor keeps it
    current. fit() also saves it once more when fit ends.
    """
    best = ModelCheckpoint(dirpath=str(ckpt_dir), filename="best-{epoch}-{step}", monitor="val/iou", mode="max")
    latest = ModelCheckpoint(dirpath=str(ckpt_dir), filename="last", enable_version_counter=False)
    return best, latest


def load_checkpoint(path) -> tuple[Path, dict]:
    """(path, loaded checkpoint); a missing or unreadable checkpoint is named before any work starts."""
    p = Path(str(path)).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"ckpt_path: no checkpoint file at {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # corrupt, truncated or not a torch file
        raise ValueError(f"ckpt_path: {p} is not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ValueError(f"ckpt_path: {p} is not a Lightning checkpoint (no state_dict)")
    return p, ckpt


def check_checkpoint(path) -> Path:
    """The checkpoint's path, once it has been opened and found to be a Lightning checkpoint."""
    return load_checkpoint(path)[0]
