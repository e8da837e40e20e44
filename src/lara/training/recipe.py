"""Where a run leaves the paper's recipe: its config against `experiment=<paper experiment>` alone.

A command-line choice (trainability=azimuth, latents.N=64, input_emb=plucker, ...) wins over the
experiment's; the run then says so at start and records the keys in metrics.json.
"""

from __future__ import annotations

import logging

from omegaconf import OmegaConf

from lara.paths import CONF_DIR
from lara.records import flat_config

log = logging.getLogger(__name__)

# Experiments that are the paper's recipe (conf/experiment/).
PAPER_EXPERIMENTS = ("paper_setting2_vis0", "paper_setting1_vis40", "paper_setting2_vis40", "nuscenes_drivable")
# What makes the recipe: the model, the optimisation, the labels and the images. Not compared:
# paths, workers, loggers, per-device batch and devices (data.total_batch is compared instead).
RECIPE_KEYS = (
    "grid", "encoder.name", "encoder.pretrained", "encoder.out_channels", "input_emb", "query", "embed_dim",
    "latents", "decoder", "azimuth_bias", "optim", "scheduler", "matmul_precision", "max_minutes",
    "data.image_size", "data.min_visibility", "data.box_raster", "data.total_batch", "data.tasks",
    "data.include_emergency", "data.cameras", "data.image_method",
    "trainer.max_epochs", "trainer.max_steps", "trainer.precision", "trainer.gradient_clip_val",
)


def recipe_values(cfg) -> dict:
    """Flat {dotted key: resolved value} of the RECIPE_KEYS of a config."""
    nodes = {}
    for key in RECIPE_KEYS:
        node = OmegaConf.select(cfg, key, default=None)
        nodes[key] = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    return flat_config(nodes)


def compose_experiment(experiment: str):
    """The config of `experiment=<name>` with nothing else on the command line."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    overrides = [f"experiment={experiment}"]
    if GlobalHydra.instance().is_initialized():  # inside a Hydra app: its own config search path
        return compose(config_name="train", overrides=overrides)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def recipe_differences(cfg, experiment: str | None) -> dict | None:
    """{key: {"recipe": value, "run": value}} where a paper experiment's run differs from its recipe.

    None when `experiment` is not one of PAPER_EXPERIMENTS; logs a warning when a key differs.
    """
    if experiment not in PAPER_EXPERIMENTS:
        return None
    recipe, run = recipe_values(compose_experiment(experiment)), recipe_values(cfg)
    diff = {k: {"recipe": recipe.get(k), "run": run.get(k)} for k in sorted(set(recipe) | set(run)) if recipe.get(k) != run.get(k)}
    if diff:
        log.warning("the recipe is no longer the paper's: %s",
                    "; ".join(f"{k}={v['run']!r} (paper recipe: {v['recipe']!r})" for k, v in diff.items()))
    return diff
