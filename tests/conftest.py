"""Pytest fixtures and session settings; shared helpers live in tests/helpers/."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("WANDB_MODE", "disabled")
torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


@pytest.fixture(autouse=True)
def no_hydra_config_left_behind():
    """A test that sets HydraConfig (helpers.compose_train) must not hand it to the next test:
    train(cfg) would take that stale config's output dir for its own."""
    yield
    from hydra.core.hydra_config import HydraConfig

    HydraConfig.instance().cfg = None


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty directory so outputs land in tmp."""
    monkeypatch.chdir(tmp_path)
    return tmp_path
