"""Shared test helpers: paths, config composition, tiny synthetic batches."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
SHARED = REPO.parent / "shared"
FIXTURE = SHARED / "data" / "nuscenes-fixture"

os.environ.setdefault("WANDB_MODE", "disabled")
torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


def compose(overrides=(), config_name="train"):
    """Compose a config as src/train.py would (without running the job)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=list(overrides))


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty directory so outputs land in tmp."""
    monkeypatch.chdir(tmp_path)
    return tmp_path
