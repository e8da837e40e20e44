"""Helpers shared by the test modules: paths and config composition, CLI runs, the nuScenes fixture,
hand-made run records, conv weight layouts.

Test modules import them from here (`from helpers import compose, run_cli`); pytest fixtures stay
in tests/conftest.py.
"""

from helpers.cli import only_run_dir, run_cli, train_one_step
from helpers.config import CONF, REPO, TINY_PRETRAINING, compose, compose_train, flatten, hydra_job
from helpers.layouts import conv_layouts
from helpers.records import write_run
from helpers.nuscenes_fixture import FIXTURE, KEYFRAME, SHARED, make_dataroot, require_fixture

__all__ = [
    "CONF", "conv_layouts", "FIXTURE", "flatten", "KEYFRAME", "REPO", "SHARED", "compose", "compose_train", "hydra_job", "make_dataroot", "only_run_dir",
    "require_fixture", "run_cli", "TINY_PRETRAINING", "train_one_step", "write_run",
]
