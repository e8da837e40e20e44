"""Pytest fixtures and session settings; shared helpers live in tests/helpers/."""

from __future__ import annotations

import os

import pytest
import torch

# Re-exported for test modules that import them from conftest.
from helpers import CONF, FIXTURE, REPO, SHARED, compose  # noqa: F401

os.environ.setdefault("WANDB_MODE", "disabled")
torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty directory so outputs land in tmp."""
    monkeypatch.chdir(tmp_path)
    return tmp_path
