"""Where a run leaves its experiment's recipe: its config against `experiment=<name>` alone.

A command-line choice (trainability=azimuth, latents.N=64, input_emb=plucker, ...) wins over the
experiment's (lara.group_choices refuses one that would be half applied); the run says at start
which keys left the recipe and records them in metrics.json.
"""

from __future__ import annotations

import logging

from lara.paths import CONF_DIR
from lara.records import result_config

log = logging.getLogger(__name__)

# Experiments that are the paper's recipe (conf/experiment/): leaving them is a warning.
PAPER_EXPERIMENTS = ("paper_setting2_vis0", "paper_setting1_vis40", "paper_setting2_vis40", "nuscenes_drivable")
# Besides the result-neutral keys (lara.records.RESULT_NEUTRAL_KEYS: names, paths, loggers,
# launchers, workers, `model`, whose values are the user-facing keys'), keys that are not the
# recipe: the seed (a replica), what the run does after fit or with a checkpoint, and where it
# runs: the per-device batch and the devices (data.total_batch is compared instead).
NOT_RECIPE = (
    "seed", "run_test", "ckpt_path", "fail_for_test", "encoder.checkpoint", "callbacks",
    "data.pin_memory", "data.batch_size", "data.val_batch_size", "data.auto_prepare",
    "trainer.devices", "trainer.num_nodes", "trainer.accelerator", "trainer.strategy", "trainer.log_every_n_steps",
)


def recipe_values(cfg) -> dict:
    """Flat {dotted key: resolved value} of a config's recipe (result_config without NOT_RECIPE)."""
    return {k: v for k, v in result_config(cfg).items() if not any(k == n or k.startswith(n + ".") for n in NOT_RECIPE)}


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
    """{key: {"recipe": value, "run": value}} for every key where the run differs from `experiment=<name>` alone.

    None without an experiment. Logs the keys at start: a warning for the paper's experiments.
    """
    if experiment is None:
        return None
    recipe, run = recipe_values(compose_experiment(experiment)), recipe_values(cfg)
    diff = {k: {"recipe": recipe.get(k), "run": run.get(k)} for k in sorted(set(recipe) | set(run)) if recipe.get(k) != run.get(k)}
    if diff:
        paper = experiment in PAPER_EXPERIMENTS
        log.log(logging.WARNING if paper else logging.INFO, "%s: %s",
                "the recipe is no longer the paper's" if paper else f"this run differs from experiment={experiment}",
                "; ".join(f"{k}={v['run']!r} ({'paper recipe' if paper else 'experiment'}: {v['recipe']!r})"
                          for k, v in diff.items()))
    return diff
