"""Checkpoint files: the callbacks that write them during fit, and the one way to open one.

Every checkpoint is opened with torch.load(weights_only=True): tensors and plain containers
only, so a crafted file cannot run code when it is opened. What the project writes needs no
allow-list: Lightning's state (loops, callbacks, optimiser and scheduler state dicts) and the
module's own keys (lara_config as a plain dict from OmegaConf.to_container, lara_choices,
lara_history) are all plain types (tests/test_checkpoints.py).
"""

from __future__ import annotations

import pickle
import re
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
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL (\S+)", str(e))
        if not found:  # not a pickle at all (a text file, a truncated file); torch's advice to load it
            # with weights_only=False is not repeated: that is what must not be done with such a file
            reason = str(e).split("WeightsUnpickler error:")[-1].strip().splitlines()[0]
            raise ValueError(f"ckpt_path: {p} is not a readable checkpoint ({reason})") from None
        raise ValueError(
            f"ckpt_path: {p} holds a Python object ({found.group(1)}) that is not a tensor or a plain container; it "
            "was refused without running it (loading such an object can run any code). Checkpoints written by "
            "src/train.py hold none: this file was written by something else."
        ) from None
    except Exception as e:  # corrupt, truncated or not a torch file
        raise ValueError(f"ckpt_path: {p} is not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ValueError(f"ckpt_path: {p} is not a Lightning checkpoint (no state_dict)")
    return p, ckpt


def check_checkpoint(path) -> Path:
    """The checkpoint's path, once it has been opened and found to be a Lightning checkpoint."""
    return load_checkpoint(path)[0]
