"""What Hydra tells a job about itself: its output dir, group choices, overrides, multirun or not."""

from __future__ import annotations

from pathlib import Path


def hydra_context() -> tuple[Path, dict, list[str], bool]:
    """(output dir, group choices, overrides, is_multirun) of the current Hydra job (cwd outside Hydra)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return Path.cwd(), {}, [], False
    hc = HydraConfig.get()
    choices = {k: v for k, v in hc.runtime.choices.items() if not k.startswith("hydra/")}
    return Path(hc.runtime.output_dir), choices, list(hc.overrides.task), hc.mode == RunMode.MULTIRUN
