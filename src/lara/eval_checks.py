"""What eval is given, checked against the checkpoint it evaluates, and what it records of that checkpoint.

check_eval_overrides(eval_cfg, checkpoint_cfg) refuses model choices given to eval that differ
from the checkpoint's (eval builds the checkpoint's model, so they would be ignored), and
checkpoint_identity(path, ckpt) is what eval's metrics.json records of the checkpoint it read.
Imports no torch, as lara.config_checks.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from lara.atomic import file_sha256
from lara.config_checks import ConfigError, show
from lara.model_keys import LARA_TARGET, model_target, without_lara_keys
from lara.records import flat_config

# Keys eval.yaml takes itself; any other key given to eval belongs to the checkpoint's config.
EVAL_KEYS = ("ckpt_path", "split", "eval", "trainer", "data", "grid", "malloc", "hydra")
# Config groups that make the model: build.build_model reads these (and the grid).
MODEL_KEYS = ("encoder", "input_emb", "query", "embed_dim", "latents", "decoder", "azimuth_bias")
_ABSENT = object()


def check_eval_overrides(eval_cfg: DictConfig, checkpoint_cfg) -> None:
    """Refuse keys given to eval that are not eval's own and differ from the checkpoint's config.

    eval builds the model the checkpoint was trained with, so `+input_emb=...` or
    `+latents.N=...` cannot change it; a value equal to the checkpoint's is accepted.
    """
    given = OmegaConf.to_container(eval_cfg, resolve=False)
    recorded = checkpoint_cfg if isinstance(checkpoint_cfg, dict) else OmegaConf.to_container(checkpoint_cfg)
    problems = []
    for top in sorted(k for k in given if k not in EVAL_KEYS):
        pairs = list(flat_config({top: given[top]}).items())
        target = f"{top}._target_"
        if any(key == target and _lookup(recorded, key) != value for key, value in pairs):
            pairs = [(key, value) for key, value in pairs if key == target]  # another class: its options are noise
        for key, value in pairs:
            stored = _lookup(recorded, key)
            if stored is _ABSENT:
                problems.append(f"{key}={show(value)}: the checkpoint's config has no such key")
            elif stored != value:
                problems.append(f"{key}={show(value)}: the checkpoint was trained with {key}={show(stored)}")
    if problems:
        raise ConfigError(
            "eval builds the model stored in the checkpoint, so these overrides would be ignored; drop them "
            f"(eval takes {', '.join(k for k in EVAL_KEYS if k != 'hydra')}):\n  " + "\n  ".join(problems)
        )


def _lookup(tree: dict, key: str):
    """tree["a"]["b"] for key "a.b", or _ABSENT."""
    for part in key.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return _ABSENT
        tree = tree[part]
    return tree


def _model_part(config: dict) -> dict:
    """The nodes of a checkpoint's config that make its model: a baseline's model node and encoder, not LaRa's keys."""
    part = {k: config[k] for k in MODEL_KEYS if k in config}
    target = model_target(config)
    if target == LARA_TARGET:
        return part
    return {"model": config.get("model"), **without_lara_keys(part, target)}


def checkpoint_identity(path, ckpt: dict) -> dict:
    """What eval's metrics.json records of the checkpoint it evaluated: its file's sha256 and model config."""
    config = ckpt.get("lara_config") or {}
    return {
        "checkpoint_sha256": file_sha256(path),
        "checkpoint_model": _model_part(config),
        "checkpoint_choices": ckpt.get("lara_choices"),
    }
