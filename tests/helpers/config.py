"""The repository's paths and its Hydra configs composed as the entry points compose them."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from lara.paths import CONF_DIR, REPO

CONF = CONF_DIR  # the tests compose the configs of the checkout that `lara` is imported from
# A tiny encoder pretraining (2 + 1 samples, 2 steps of 4 images) for runs of the default recipe
# (trainability=pretrained_residual), which would otherwise pretrain for minutes: add a cache_dir.
TINY_PRETRAINING = ["encoder_pretraining.num_samples=2", "encoder_pretraining.eval_samples=1",
                    "encoder_pretraining.steps=2", "encoder_pretraining.batch_size=4",
                    "encoder_pretraining.log_every=1"]


def flatten(tree: dict) -> dict:
    """{dotted key: leaf} of a nested dict, written here rather than taken from lara (the tests check lara's)."""
    flat = {}

    def walk(prefix, value):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        else:
            flat[prefix] = value

    walk("", tree)
    return flat


def compose(overrides=(), config_name="train"):
    """Compose a config as src/train.py would (without running the job)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=list(overrides))


def _compose_with_hydra_node(overrides):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return hydra_compose("train", overrides=list(overrides), return_hydra_config=True)


def compose_train(overrides: list[str]):
    """The train config with its `hydra` node, set as the current HydraConfig (launchers read it)."""
    from hydra.core.hydra_config import HydraConfig

    cfg = _compose_with_hydra_node(overrides)
    HydraConfig.instance().set_config(cfg)
    return cfg


@contextmanager
def hydra_job(overrides, output_dir: Path, multirun: bool = False):
    """The task config of a train.py job writing to output_dir, with HydraConfig set as Hydra's run
    (or, with `multirun`, a sweep's point) sets it.

    In-process runs of the function an entry point calls (`train(cfg)`), without a subprocess.
    """
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    cfg = _compose_with_hydra_node(overrides)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir)
        if multirun:
            cfg.hydra.mode = "MULTIRUN"
    HydraConfig.instance().set_config(cfg)
    task = cfg.copy()
    with open_dict(task):
        del task["hydra"]
    try:
        yield task
    finally:
        HydraConfig.instance().cfg = None
