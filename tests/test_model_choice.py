"""`model=` chooses the network: a LaRa setting given to a baseline is refused naming the model, and
a baseline's record holds its own settings, not LaRa's (lara.model_keys, lara.records)."""

import json

import pytest
from hydra import compose as hydra_compose
from hydra import initialize_config_dir

from helpers import CONF, TINY_PRETRAINING, run_cli
from lara.config_checks import ConfigError
from lara.model_keys import check_model_keys, lara_nodes, model_options
from lara.records import config_changes, result_config

BASELINES = [m for m in model_options() if m != "lara"]


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return hydra_compose("train", overrides, return_hydra_config=True)


def _check(overrides):
    cfg = _compose(overrides)
    check_model_keys(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices))
    return cfg


def test_the_model_group_has_lara_and_the_three_baselines():
    assert set(model_options()) == {"lara", "lift_splat", "cvt", "simple_bev"}
    # LaRa's own nodes are read from conf/model/lara.yaml's interpolations, plus the embedding groups
    assert set(lara_nodes()) == {"embed_dim", "latents", "decoder", "azimuth_bias", "input_emb", "query"}


@pytest.mark.parametrize("model", BASELINES)
@pytest.mark.parametrize("setting, named", [
    ("latents.N=64", "latents.N=64 is a setting of LaRa"),
    ("decoder.heads=8", "decoder.heads=8 is a setting of LaRa"),
    ("input_emb=plucker", "input_emb=plucker: only LaRa takes an input embedding"),
    ("query=fourier", "query=fourier: only LaRa takes a BEV query embedding"),
    ("trainability=residual", "trainability=residual sets LaRa's decoder.residual=True"),
    ("experiment=paper_setting2_vis0", "experiment=paper_setting2_vis0 sets LaRa's"),
])
def test_a_lara_setting_with_a_baseline_is_refused_naming_the_model(model, setting, named):
    with pytest.raises(ConfigError) as err:
        _check([f"model={model}", setting] + (["data.dataroot=/x"] if setting.startswith("experiment=") else []))
    message = str(err.value)
    assert named in message
    assert f"model={model} does not read" in message or f"model={model} has none" in message
    assert f"The settings of model={model} are model.<key>" in message


def test_lara_settings_are_lara_s_and_a_baseline_alone_is_fine():
    _check(["latents.N=64", "input_emb=plucker", "trainability=residual"])  # model=lara: its own keys
    for model in BASELINES:
        _check([f"model={model}"])  # train.yaml's own LaRa values are not a choice the user made


@pytest.mark.parametrize("model", BASELINES)
def test_a_baseline_records_its_settings_and_not_lara_s(model):
    config = result_config(_compose([f"model={model}"]))
    assert not [k for k in config if k.split(".")[0] in lara_nodes()]
    assert config["model._target_"].startswith(f"lara.model.{model}.")
    own = [k for k in config if k.startswith("model.") and k != "model._target_"]
    assert own, "the baseline's own settings are compared and recorded"
    # a changed setting of the model is a changed config (a finished sweep point is not skipped)
    key = own[0]
    changed = dict(config, **{key: "something else"})
    assert config_changes(config, changed) == [f"{key}: {config[key]!r} -> 'something else'"]


def test_lara_s_record_keeps_the_keys_it_had():
    # conf/model/lara.yaml only interpolates keys compared themselves: no model.* key, so a record
    # made before the model group had other options compares equal.
    config = result_config(_compose([]))
    assert not [k for k in config if k.startswith("model.")]
    assert config["latents.N"] == 128 and "input_emb._target_" in config


def test_lift_splat_trains_end_to_end_from_the_command_line(tmp_path):
    run = tmp_path / "run"
    run_cli(["model=lift_splat", "debug=fast_dev_run", f"hydra.run.dir={run}", *TINY_PRETRAINING,
             f"encoder_pretraining.cache_dir={tmp_path / 'encoders'}"], cwd=tmp_path)
    record = json.loads((run / "metrics.json").read_text())
    assert record["status"] == "ok" and record["choices"]["model"] == "lift_splat"
    assert "input_emb" not in record["choices"] and "latents.N" not in record["hparams"]
    assert record["num_params"] > 0


def test_a_lara_key_on_the_command_line_is_refused_before_anything_is_built(tmp_path):
    run = tmp_path / "run"
    out = run_cli(["model=lift_splat", "latents.N=64", f"hydra.run.dir={run}"], cwd=tmp_path, check=False)
    assert out.returncode != 0
    assert "latents.N=64 is a setting of LaRa (model=lara); model=lift_splat does not read it" in out.stderr + out.stdout
    assert not (run / "metrics.json").exists()


def test_a_lara_config_written_with_its_model_arguments_compares_equal():
    # A checkpoint's config holds LaRa's resolved model.<argument>s; they follow latents.N etc., which are compared.
    config = result_config(_compose([]))
    with_args = dict(config, **{"model._target_": "lara.model.lara.LaRa", "model.num_latents": 128})
    assert config_changes(with_args, config) == []
    assert config_changes(with_args, dict(config, **{"latents.N": 64})) == ["latents.N: 128 -> 64"]


def test_a_key_of_one_model_given_to_another_is_refused_naming_both():
    with pytest.raises(ConfigError) as err:
        _check(["experiment=cvt_setting2_vis40", "model=lift_splat", "data.dataroot=/x"])
    assert "model.dim=128 is not a setting of model=lift_splat" in str(err.value)
    assert "experiment=cvt_setting2_vis40" in str(err.value)
    with pytest.raises(ConfigError, match=r"model.foo=1 is not a setting of model=lara(.|\n)*LaRa's settings are latents"):
        _check(["+model.foo=1"])
    for experiment in ("lift_splat_setting2_vis0", "cvt_setting1_vis40", "cvt_setting2_vis40", "simple_bev_setting2_vis0"):
        _check([f"experiment={experiment}", "data.dataroot=/x"])  # each paper experiment of a baseline is whole


def test_evals_record_of_a_baseline_checkpoint_names_its_model_not_lara_s_keys():
    from omegaconf import OmegaConf

    from lara.eval_checks import _model_part

    lift = OmegaConf.to_container(_compose(["model=lift_splat"]), resolve=False)
    part = _model_part(lift)
    assert part["model"]["_target_"] == "lara.model.lift_splat.LiftSplat" and "encoder" in part
    assert not set(part) & set(lara_nodes())
    lara = OmegaConf.to_container(_compose([]), resolve=False)
    assert "latents" in _model_part(lara) and "model" not in _model_part(lara)


def test_a_record_made_before_the_trainer_had_a_target_is_the_same_config():
    config = result_config(_compose([]))
    assert config["trainer._target_"] == "lightning.Trainer"
    before = {k: v for k, v in config.items() if k != "trainer._target_"}
    assert config_changes(before, config) == [] and config_changes(config, before) == []
    assert config_changes(before, {**config, "trainer._target_": "my.Trainer"}) == [
        "trainer._target_: 'lightning.Trainer' -> 'my.Trainer'"]
