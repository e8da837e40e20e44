"""A group chosen on the command line keeps its values whatever experiment or sweep is also chosen,
or the run is refused naming both (lara.group_choices); bundles do not restate what their groups set."""

import pytest
import yaml
from hydra import compose as hydra_compose
from hydra import initialize_config_dir

from helpers import CONF, flatten, run_cli
from lara.config_checks import ConfigError
from lara.group_choices import check_choices_kept, dropped_choices, merge_order, option_values
from lara.recipe import recipe_differences

GROUPS = ("conventions", "trainability", "data", "encoder", "query", "input_emb", "grid", "optim_recipe",
          "trainer", "logger", "launcher", "model")
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))

# The combinations that cannot work as written, and why (the rest of the matrix must compose with
# every value of the chosen option kept).
REFUSED = {
    # conventions=v1 (the CPU tables' conventions) sets the mobilenet's pixel offset 3.5 and stretch resize
    ("cpu_demo_v1", "encoder=efficientnet_b4"): {"encoder.pixel_offset", "encoder.stride16_resize"},
    ("cpu_demo_v1", "encoder=tf_efficientnet_b4"): {"encoder.pixel_offset", "encoder.stride16_resize"},
    ("cpu_demo_v1", "encoder=lss_efficientnet_b0"): {"encoder.pixel_offset", "encoder.stride16_resize"},
    ("cpu_demo_v1", "encoder=simple_bev_resnet101"): {"encoder.pixel_offset", "encoder.stride16_resize"},
    ("cpu_demo_v1", "encoder=cvt_efficientnet_b4"): {"encoder.pixel_offset"},  # it keeps no stride16_resize: unfused
    # the nuScenes recipes on SimScenes: their total batch of 8 (by gradient accumulation), vis > 40 %,
    # the drivable task, the smoke test's half-size images
    ("nuscenes_drivable", "data=simscenes"): {"data.tasks", "data.total_batch"},
    ("nuscenes_mini_smoke", "data=simscenes"): {"data.image_size"},
    ("paper_setting1_vis40", "data=simscenes"): {"data.min_visibility", "data.total_batch"},
    ("paper_setting2_vis0", "data=simscenes"): {"data.total_batch"},
    ("paper_setting2_vis40", "data=simscenes"): {"data.min_visibility", "data.total_batch"},
    # the baselines' official recipes likewise: their batch, image size and visibility
    ("cvt_setting1_vis40", "data=simscenes"): {"data.min_visibility", "data.total_batch"},
    ("cvt_setting2_vis40", "data=simscenes"): {"data.min_visibility", "data.total_batch"},
    ("lift_splat_setting2_vis0", "data=simscenes"): {"data.image_size", "data.total_batch"},
    ("simple_bev_setting2_vis0", "data=simscenes"): {"data.batch_size", "data.image_size", "data.total_batch"},
    # the paper's SyncBatchNorm on CPU DDP, which has none (give trainer.sync_batchnorm=false)
    **{(e, "trainer=ddp_cpu"): {"trainer.sync_batchnorm"}
       for e in ("nuscenes_drivable", "paper_setting1_vis40", "paper_setting2_vis0", "paper_setting2_vis40")},
    # trainer=default holds the demo's schedule (3,000 steps): a test-sized experiment on it would
    # lose its own few steps (trainer=cpu / gpu set only the device and keep them)
    ("nuscenes_mini_smoke", "trainer=default"): {"trainer.max_epochs", "trainer.max_steps", "trainer.limit_val_batches",
                                                 "trainer.limit_test_batches", "trainer.log_every_n_steps"},
    ("tiny", "trainer=default"): {"trainer.max_epochs", "trainer.max_steps", "trainer.log_every_n_steps",
                                  "trainer.enable_progress_bar"},
    # experiment=tiny is a 20 m x 20 m grid of 32 x 64 images
    ("tiny", "data=nuscenes"): {"data.image_size"},
    ("tiny", "grid=setting1"): {"grid.x_min", "grid.x_max", "grid.y_min", "grid.y_max", "grid.resolution"},
    ("tiny", "grid=setting2"): {"grid.x_min", "grid.x_max", "grid.y_min", "grid.y_max", "grid.resolution"},
    # the geometry-free CPU recipe's AdamW 1e-3 against the nuScenes recipes' own learning rates (Lift-Splat's is 1e-3 too)
    **{(e, f"trainability={recipe}"): {"optim.lr"}
       for recipe in ("pretrained_residual", "pretrained_depth_residual")
       for e in ("cvt_setting1_vis40", "cvt_setting2_vis40", "nuscenes_drivable",
                 "paper_setting1_vis40", "paper_setting2_vis0", "paper_setting2_vis40", "simple_bev_setting2_vis0")},
}


def _own_values(group: str, option: str, written_for: str | None = None) -> dict:
    """What choosing conf/<group>/<option>.yaml over `written_for` (the option the experiment refines)
    sets, read with plain YAML (not lara's reader): its own values, and those of the options of its
    group it builds on (`defaults: [- pretrained_residual]`) where `written_for` holds other values."""
    own = _file_values(group, option, inherited=False)
    base = _file_values(group, written_for, inherited=True) if written_for else {}
    inherited = {k: v for k, v in _file_values(group, option, inherited=True).items()
                 if k not in own and (k not in base or base[k] != v)}
    return {**inherited, **own}


def _file_values(group: str, option: str, inherited: bool) -> dict:
    path = CONF / group / f"{option}.yaml"
    if not path.exists():
        return {}
    loaded = yaml.safe_load(path.read_text()) or {}
    values = {}
    for entry in loaded.pop("defaults", None) or []:
        if (inherited and isinstance(entry, str) and entry != "_self_" and not entry.startswith("/")
                and "@" not in entry):  # an entry with @ puts that option's values elsewhere
            values.update(_file_values(group, entry, inherited=True))
    if "@package _global_" not in path.read_text().split("\n", 1)[0]:
        loaded = {group: loaded}
    return {**values, **flatten(loaded)}


def _select(container: dict, key: str):
    for part in key.split("."):
        container = container[part]
    return container


def test_the_matrix_of_experiments_and_group_choices():
    """Every experiment (and none) x every option of the groups a user picks: kept, or refused as REFUSED says."""
    from omegaconf import OmegaConf

    combos, refused = 0, {}
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for experiment in [None, *EXPERIMENTS]:
            alone = hydra_compose("train", [f"experiment={experiment}"] if experiment else [],
                                  return_hydra_config=True).hydra.runtime.choices
            for group in GROUPS:
                for path in sorted((CONF / group).glob("*.yaml")):
                    choice = f"{group}={path.stem}"
                    overrides = ([f"experiment={experiment}"] if experiment else []) + [choice]
                    cfg = hydra_compose("train", overrides, return_hydra_config=True)
                    combos += 1
                    raw = OmegaConf.to_container(cfg, resolve=False)
                    lost = {k for k, v in _own_values(group, path.stem, alone[group]).items() if _select(raw, k) != v}
                    if experiment is not None and alone[group] == path.stem:
                        lost = set()  # the option the experiment was written for: its values refine it
                    lines = dropped_choices(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices))
                    assert bool(lines) == bool(lost), (overrides, lines, lost)
                    if lost:
                        refused[(experiment, choice)] = lost
                        for key in lost:  # each line names the key, the choice and the config that overwrote it
                            line = next(line for line in lines if f" {key}=" in line)
                            assert line.startswith(choice) and ("experiment=" in line or "conventions=" in line), line
    assert combos == (1 + len(EXPERIMENTS)) * sum(len(list((CONF / g).glob("*.yaml"))) for g in GROUPS)
    assert refused == REFUSED, ({k: v for k, v in refused.items() if REFUSED.get(k) != v},
                                [k for k in REFUSED if k not in refused])
    print(f"{combos} combinations, {len(refused)} refused")


def test_a_key_given_on_the_command_line_settles_the_conflict(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        def lines(*overrides):
            cfg = hydra_compose("train", list(overrides), return_hydra_config=True)
            return cfg, dropped_choices(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices))

        cfg, refused = lines("experiment=tiny", "data=nuscenes", "data.dataroot=/x")
        assert refused == ["data=nuscenes sets data.image_size=[224, 480], but experiment=tiny sets it to [32, 64] after it"]
        for size in ("[32,64]", "[224,480]"):  # either value, once the user has said which
            cfg, refused = lines("experiment=tiny", "data=nuscenes", "data.dataroot=/x", f"data.image_size={size}")
            assert refused == [] and list(cfg.data.image_size) == yaml.safe_load(size)
        cfg, refused = lines("experiment=paper_setting2_vis0", "data=nuscenes", "data.dataroot=/x")
        assert refused == [] and cfg.data.total_batch == 8  # the README's command: the experiment's own data choice
        cfg = hydra_compose("train", ["experiment=tiny", "grid=setting2"], return_hydra_config=True)
        with pytest.raises(ConfigError, match="half applied"):
            check_choices_kept(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices))


def test_a_half_applied_choice_is_refused_before_anything_is_built(tmp_path):
    result = run_cli(["experiment=tiny", "grid=setting2", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, check=False)
    assert result.returncode == 1
    assert "grid=setting2 sets grid.x_min=-50.0, but experiment=tiny sets it to -10.0 after it" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_trainability_keeps_its_values_under_every_experiment_and_the_record_names_them():
    """The issue's probe: the curriculum's fade was dropped by the paper experiment, and the record named only kappa."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", ["experiment=paper_setting2_vis0", "trainability=azimuth_curriculum",
                                      "data.dataroot=/x"])
    assert (cfg.azimuth_bias.kappa, cfg.azimuth_bias.fade_steps) == (16.0, 1000)
    assert recipe_differences(cfg, "paper_setting2_vis0") == {
        "azimuth_bias.fade_steps": {"recipe": 0, "run": 1000},
        "azimuth_bias.kappa": {"recipe": 0.0, "run": 16.0},
        "latents.init_std": {"recipe": 0.02, "run": 1.0},
    }


BUNDLES = [("experiment", e) for e in EXPERIMENTS] + [("sweep", p.stem) for p in sorted((CONF / "sweep").glob("*.yaml"))]


@pytest.mark.parametrize("bundle", BUNDLES, ids=lambda b: f"{b[0]}={b[1]}")
def test_bundles_hold_only_what_they_change(bundle):
    """An experiment or sweep sets no key that trainability or conventions own (it selects an option
    instead), and restates no value its own group choices already set."""
    kind, name = bundle
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", [f"{kind}={name}"], return_hydra_config=True)
    choices = dict(cfg.hydra.runtime.choices)
    own = option_values(kind, name)
    recipe_groups = ("conventions", "trainability")
    for group in recipe_groups:
        for path in (CONF / group).glob("*.yaml"):
            theirs = option_values(group, path.stem)
            shared = set(own) & set(theirs)
            if kind == "experiment":
                # an experiment's own learning rate beside a trainability option's: allowed only where the
                # pair is refused (the matrix above proves the refusal names the key) or the values agree
                shared -= REFUSED.get((name, f"{group}={path.stem}"), set())
                shared -= {k for k in shared if own[k] == theirs[k]}
            assert not shared, f"{kind}={name} sets keys {group}= owns: {sorted(shared)}"
    for group in merge_order()[: merge_order().index("_self_")]:
        restated = {k for k, v in option_values(group, str(choices[group])).items() if own.get(k, object()) == v}
        assert not restated, f"{kind}={name} restates {group}={choices[group]}'s {sorted(restated)}"


def test_trainability_and_conventions_hold_only_what_they_change():
    train = yaml.safe_load((CONF / "train.yaml").read_text())
    for group in ("trainability", "conventions"):
        for path in (CONF / group).glob("*.yaml"):
            for key, value in option_values(group, path.stem).items():
                try:
                    base = _select(train, key)
                except (KeyError, TypeError):
                    continue
                assert base != value, f"{group}={path.stem} restates train.yaml's {key}={value!r}"


def test_a_bundle_gives_way_to_a_later_group_but_not_to_a_later_bundle():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        def lines(*overrides):
            cfg = hydra_compose("train", list(overrides), return_hydra_config=True)
            return cfg, dropped_choices(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices))

        cfg, refused = lines("experiment=paper_setting2_vis0", "optim_recipe=official_code", "data.dataroot=/x")
        assert refused == [] and cfg.optim.lr == 1e-3  # the official code's optimiser over the paper's
        cfg, refused = lines("sweep=input_embeddings_cpu", "experiment=tiny")
        assert refused == ["experiment=tiny sets trainer.max_steps=4, but sweep=input_embeddings_cpu sets it to 2500 after it"]


@pytest.mark.parametrize("extra", [["trainer=ddp", "trainer.devices=4"], ["launcher=slurm"], ["trainer=gpu"]],
                         ids=["ddp", "slurm", "gpu"])
def test_the_documented_paper_commands_are_kept_whole(extra):
    """docs/nuscenes.md's commands: the paper's fp32 and synchronised batch norm on GPUs."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", ["data=nuscenes", "data.dataroot=/x", "experiment=paper_setting2_vis0", *extra],
                            return_hydra_config=True)
    assert dropped_choices(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices)) == []
    assert cfg.trainer.precision == 32 and cfg.trainer.sync_batchnorm is True
