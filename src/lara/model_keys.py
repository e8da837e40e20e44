"""Which settings belong to which model: LaRa's keys are refused, not ignored, with a baseline.

`model=` chooses the network (conf/model/: lara, lift_splat, cvt, simple_bev). LaRa reads its
settings from user-facing nodes (`latents.N`, `decoder.heads`, `azimuth_bias.kappa`, ...; the
interpolations of conf/model/lara.yaml) and from the `input_emb` and `query` groups; a baseline
reads its own settings from its model node (`model.depth_bins`, ...). A LaRa setting chosen on
the command line (a key, or a group option that sets one) with another model would change
nothing, so the run is refused naming the model. The same nodes are left out of what a
baseline's run records (`lara.records.result_config`): the record holds what was built.

Imports neither torch nor Lightning (a reader of records loads this).
"""

from __future__ import annotations

from functools import lru_cache

from omegaconf import DictConfig, OmegaConf

from lara.paths import CONF_DIR

LARA_TARGET = "lara.model.lara.LaRa"
# Groups whose option is built only for LaRa: lara.training.build.build_model gives the model
# an input and a query embedding only when it is LaRa.
EMBEDDING_GROUPS = {"input_emb": "an input embedding", "query": "a BEV query embedding"}


def model_options() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "model").glob("*.yaml"))


@lru_cache(maxsize=None)
def option_targets(group: str) -> dict[str, str]:
    """{option: the class its file builds} of a config group (conf/<group>/<option>.yaml): the one
    registry of a group's options, e.g. option_targets("input_emb")["rays"]."""
    return {p.stem: str(OmegaConf.load(p).get("_target_")) for p in sorted((CONF_DIR / group).glob("*.yaml"))}


def model_target(cfg) -> str:
    """The model class a config builds (a config saved before the model group builds LaRa)."""
    target = OmegaConf.select(cfg, "model._target_", default=None) if isinstance(cfg, DictConfig) else \
        (cfg.get("model") or {}).get("_target_")
    return str(target or LARA_TARGET)


@lru_cache(maxsize=None)
def lara_nodes() -> tuple[str, ...]:
    """The top-level config nodes only LaRa reads: those conf/model/lara.yaml interpolates, and the embedding groups."""
    from lara.config_checks import user_key  # lazily: config_checks imports this module

    raw = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model" / "lara.yaml"), resolve=False)
    nodes = {key.split(".")[0] for value in raw.values() if (key := user_key(value))}
    return tuple(sorted(nodes)) + tuple(EMBEDDING_GROUPS)


def is_lara_key(key: str) -> bool:
    return key.split(".")[0] in lara_nodes()


def without_lara_keys(container: dict, target: str | None = None) -> dict:
    """A resolved config (plain containers) less LaRa's nodes when it builds another model (its
    model node's `target`, read from the container when not given)."""
    if (target or model_target(container)) == LARA_TARGET:
        return container
    return {k: v for k, v in container.items() if k not in lara_nodes()}


def own_model_keys(model: str) -> list[str]:
    """The keys of the model node that conf/model/<model>.yaml defines (`_target_` first)."""
    from lara.group_choices import option_values

    return [k.split(".")[1] for k in option_values("model", model) if k.startswith("model.")]


def foreign_model_keys(cfg, model: str | None) -> list[str]:
    """model.<key>s the composed config holds that conf/model/<model>.yaml does not define (an
    experiment written for another model, `+model.<key>=`): the constructor would reject them."""
    node = cfg.get("model") if isinstance(cfg, DictConfig) else None
    if model is None or not isinstance(node, DictConfig) or not (CONF_DIR / "model" / f"{model}.yaml").exists():
        return []
    own = set(own_model_keys(model))
    return [k for k in node if k not in own]


def model_key_problems(cfg, overrides: list[str], choices: dict) -> list[str]:
    """One line per LaRa setting the command line chose for a run of another model, and per
    model.<key> that the chosen model does not have."""
    from lara.config_checks import show
    from lara.group_choices import _parsed, option_values

    model = choices.get("model") or model_target(cfg)
    foreign = [f"model.{k}={show(cfg.model.get(k))} is not a setting of model={model} (set by the command line or "
               f"{'experiment=' + str(choices['experiment']) if choices.get('experiment') else 'a config merged after it'})"
               for k in foreign_model_keys(cfg, choices.get("model"))]
    if model_target(cfg) == LARA_TARGET:
        return foreign
    groups, keys = _parsed(overrides, choices)
    lines = [f"{key}={show(OmegaConf.select(cfg, key, default=None))} is a setting of LaRa (model=lara); "
             f"model={model} does not read it" for key in keys if is_lara_key(key)]
    for group, option in groups.items():
        if group in EMBEDDING_GROUPS:
            lines.append(f"{group}={option}: only LaRa takes {EMBEDDING_GROUPS[group]}; model={model} has none")
            continue
        values = option_values(group, option, inherited=True)
        lara = sorted(k for k in values if is_lara_key(k))
        if lara:
            shown = ", ".join(f"{k}={show(v)}" for k, v in values.items() if k in lara[:3])
            lines.append(f"{group}={option} sets LaRa's {shown}{' ...' if len(lara) > 3 else ''}; "
                         f"model={model} does not read {'it' if len(lara) == 1 else 'them'}")
    return foreign + lines


def check_model_keys(cfg, overrides: list[str] | None = None, choices: dict | None = None) -> None:
    """Raise ConfigError when the command line sets a LaRa setting for another model (module doc)."""
    if overrides is None or choices is None:
        from lara.hydra_context import hydra_context

        _, choices, overrides, _ = hydra_context()
        if not choices:  # not a Hydra job
            return
    lines = model_key_problems(cfg, overrides, choices)
    if lines:
        from lara.config_checks import ConfigError

        own = [k for k in own_model_keys(str(choices.get("model"))) if k != "_target_"]
        raise ConfigError(
            "a setting chosen on the command line does not apply to the chosen model (checked before anything "
            "was built):\n  " + "\n  ".join(lines)
            + (f"\nThe settings of model={choices.get('model')} are model.<key>: {', '.join(own) or '(none)'}"
               if choices.get("model") != "lara" else "\nLaRa's settings are latents.*, decoder.*, azimuth_bias.*, "
               "embed_dim, input_emb= and query= (conf/model/lara.yaml reads them)")
            + f"; the models are {', '.join(model_options())}."
        )
