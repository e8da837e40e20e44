"""A group option chosen on the command line keeps every value it sets, or the run is refused.

Hydra merges the configs of a run in the order of train.yaml's defaults list (conf/train.yaml):
the groups (data, encoder, query, ...), train.yaml itself, conventions, trainability, then the
experiment and the sweep file, the last one winning. So `experiment=paper_setting2_vis0
data=simscenes` would take data=simscenes' renderer but the experiment's 224 x 480 image size:
the user's choice half applied. Such a run is refused before anything is built, naming the key,
both values and the config that overwrote it. A key given on the command line
(`data.image_size=[56,120]`) is the user's word on that key and always wins, so giving it
resolves the conflict either way. A choice the experiment or sweep makes itself
(`data=nuscenes` with a paper experiment) is the option those values were written for, so it is
never a conflict. docs/configs.md has the merge order and who owns which key.
"""

from __future__ import annotations

from functools import lru_cache

from omegaconf import OmegaConf

from lara.config_checks import ConfigError, show
from lara.hydra_context import hydra_context
from lara.paths import CONF_DIR
from lara.records import flat_config


@lru_cache(maxsize=None)
def _train_yaml() -> dict:
    """conf/train.yaml as written (its defaults list included, interpolations unresolved)."""
    return OmegaConf.to_container(OmegaConf.load(CONF_DIR / "train.yaml"), resolve=False)


@lru_cache(maxsize=None)
def merge_order() -> tuple[str, ...]:
    """The groups of train.yaml's defaults list in the order Hydra merges them ("_self_": train.yaml)."""
    order = []
    for entry in _train_yaml()["defaults"]:
        order.append(entry if isinstance(entry, str) else next(iter(entry)))
    return tuple(order)


def _option_file(group: str, option: str):
    return CONF_DIR / group / f"{option}.yaml"


def _package(path) -> str:
    """Where a config file's keys land: "" for `# @package _global_`, else its group (a.b for a/b)."""
    for line in path.read_text().splitlines()[:3]:
        if line.replace(" ", "").startswith("#@package"):
            package = line.split("_global_")[-1] if "_global_" in line else line.split("package", 1)[1]
            return package.strip().lstrip(".")
    return path.parent.relative_to(CONF_DIR).as_posix().replace("/", ".")


@lru_cache(maxsize=None)
def option_values(group: str, option: str, inherited: bool = False) -> dict:
    """{dotted key: raw value} that conf/<group>/<option>.yaml sets itself (interpolations unresolved).

    inherited=True adds what it takes from other options of its group (`defaults: [- default]`,
    an experiment built on another one), those first so that its own values win.
    """
    path = _option_file(group, option)
    if not path.exists():
        return {}
    loaded = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    values = {}
    if inherited:
        for entry in loaded.get("defaults", []):
            if isinstance(entry, str) and entry != "_self_" and not entry.startswith("/"):
                values.update(option_values(group, entry, inherited=True))
    loaded.pop("defaults", None)
    package = _package(path)
    own = flat_config({package: loaded} if package else loaded)
    values.update({k: v for k, v in own.items() if v != {}})
    return values


@lru_cache(maxsize=None)
def _defaults_of(group: str, option: str) -> tuple:
    """The defaults-list entries of an option, those of the options of its group it builds on first."""
    path = _option_file(group, option)
    if not path.exists():
        return ()
    entries = []
    for entry in OmegaConf.to_container(OmegaConf.load(path), resolve=False).get("defaults", []):
        if isinstance(entry, str) and entry != "_self_" and not entry.startswith("/"):
            entries.extend(_defaults_of(group, entry))
        else:
            entries.append(entry)
    return tuple(entries)


def choice_without_command_line(group: str, choices: dict) -> str | None:
    """The option `group` would have if the command line did not choose it: train.yaml's default,
    or the one an experiment or sweep merged after it selects (`override /group: option`)."""
    order = merge_order()
    option = None
    for entry in _train_yaml()["defaults"]:
        if not isinstance(entry, str) and group in entry:
            option = entry[group]
    for name in order[order.index(group) + 1:] if group in order else ():
        bundle = choices.get(name)
        if name == "_self_" or bundle is None:
            continue
        for entry in _defaults_of(name, str(bundle)):
            if isinstance(entry, dict) and f"override /{group}" in entry:
                option = entry[f"override /{group}"]
    return None if option is None else str(option)


def _raw(cfg) -> dict:
    container = OmegaConf.to_container(cfg, resolve=False)
    container.pop("hydra", None)
    return flat_config(container)


def _parsed(overrides: list[str], choices: dict) -> tuple[dict[str, str], list[str]]:
    """({group: option} chosen on the command line, [dotted keys set on the command line])."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    groups, keys = {}, []
    for o in OverridesParser.create().parse_overrides(list(overrides)):
        name = o.key_or_group
        if name.startswith("hydra.") or name.startswith("hydra/"):
            continue
        if name in choices and (CONF_DIR / name).is_dir() and choices[name] is not None:
            groups[name] = str(choices[name])
        else:
            keys.append(name)
    return groups, keys


def _given(key: str, keys: list[str]) -> bool:
    """Whether the command line set this key, a node above it or one below it."""
    return any(key == k or key.startswith(k + ".") or k.startswith(key + ".") for k in keys)


def _overwriters(key: str, group: str, choices: dict) -> list[str]:
    """The choices merged after `group` whose configs set `key` ("group=option"), latest last."""
    order = merge_order()
    later = order[order.index(group) + 1:] if group in order else ()
    found = []
    for name in later:
        option = choices.get(name)
        if name != "_self_" and option is not None and key in option_values(name, str(option), inherited=True):
            found.append(f"{name}={option}")
        if name == "_self_" and key in _train_yaml_values():
            found.append("conf/train.yaml")
    return found


@lru_cache(maxsize=None)
def _train_yaml_values() -> dict:
    """The keys train.yaml sets itself (without its defaults list and hydra node), flat."""
    return flat_config({k: v for k, v in _train_yaml().items() if k not in ("defaults", "hydra")})


# Bundles of choices and values. Their own values give way to a group option merged after them
# (optim_recipe=official_code over a paper experiment's optimiser: recorded in recipe_differences);
# only a later bundle (a sweep over an experiment) makes a bundle half applied.
BUNDLES = ("experiment", "sweep")


def chosen_values(group: str, option: str, written_for: str | None) -> dict:
    """The values choosing `option` over `written_for` (the option without the command line) sets: its
    own, and those it takes from the options of its group it builds on where they differ from what
    `written_for` holds. So a recipe built on another one (trainability=pretrained_depth_residual on
    pretrained_residual) keeps the learning rate it takes from it, while the base that every trainer
    option builds on (trainer/default.yaml) stays the experiment's to refine."""
    own = option_values(group, option)
    base = option_values(group, written_for, inherited=True) if written_for else {}
    inherited = {k: v for k, v in option_values(group, option, inherited=True).items()
                 if k not in own and (k not in base or base[k] != v)}
    return {**inherited, **own}


def dropped_choices(cfg, overrides: list[str], choices: dict) -> list[str]:
    """One line per value a command-line group choice sets that the composed config does not hold."""
    groups, keys = _parsed(overrides, choices)
    final = _raw(cfg)
    lines = []
    for group, option in groups.items():
        written_for = choice_without_command_line(group, choices)
        if option == written_for:
            continue  # the option the experiment or sweep was written for: its values are the refinement
        for key, value in chosen_values(group, option, written_for).items():
            if _given(key, keys) or final.get(key, value) == value:
                continue
            by = _overwriters(key, group, choices)
            if group in BUNDLES:
                by = [b for b in by if b.split("=", 1)[0] in BUNDLES]
                if not by:
                    continue
            by = by or ["a config merged after it"]
            lines.append(f"{group}={option} sets {key}={show(value)}, but {' and '.join(by)} "
                         f"set{'s' if len(by) == 1 else ''} it to {show(final.get(key))} after it")
    return lines


def check_choices_kept(cfg, overrides: list[str] | None = None, choices: dict | None = None) -> None:
    """Raise ConfigError when a group chosen on the command line would lose a value (see the module doc).

    overrides and choices default to the current Hydra job's (no check outside a Hydra job).
    """
    if overrides is None or choices is None:
        _, choices, overrides, _ = hydra_context()
        if not choices:  # not a Hydra job
            return
    lines = dropped_choices(cfg, overrides, choices)
    if lines:
        raise ConfigError(
            "a choice on the command line would be half applied (checked before anything was built):\n  "
            + "\n  ".join(lines)
            + "\nSay which value you want on the command line (key=value wins over every config), "
              "or leave out one of the two choices."
        )
