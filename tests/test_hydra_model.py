"""The model, its loggers and callbacks built by Hydra: conf/model/lara.yaml, conf/logger/,
callbacks.extra, the azimuth prior as a module with its fade callback, conf/debug/."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import lightning as L
import pytest
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import EarlyStopping, LearningRateMonitor, Timer
from lightning.pytorch.loggers import CSVLogger, WandbLogger
from omegaconf import OmegaConf

from helpers import compose
from lara.geometry import BevGrid
from lara.model.azimuth_prior import AzimuthPrior
from lara.training.build import build_datamodule, build_logger, build_model, build_module, build_trainer
from lara.config_checks import config_problems
from lara.training.callbacks import AzimuthPriorFade, BevExampleImages, logging_callbacks

PAPER = ["experiment=paper_setting2_vis0", "data.dataroot=/nonexistent", "encoder.pretrained=false"]
# Every model argument a different number, so an argument read from the wrong key shows.
DISTINCT = ["experiment=tiny", "embed_dim=24", "latents.N=12", "latents.M=40", "latents.L=3", "latents.cross_heads=8",
            "latents.self_heads=5", "latents.mlp_ratio=2.0", "latents.init_std=0.5", "decoder.heads=4",
            "decoder.query_dim=36", "decoder.bev_cnn_width=6", "decoder.residual=true", "azimuth_bias.kappa=3.0",
            "azimuth_bias.learned=true", "latents.logit_scale=7.0", "decoder.logit_scale=9.0"]


def old_lara_arguments(cfg) -> dict:
    """The LaRa arguments the builder took from the config by hand before conf/model/lara.yaml
    (with the geometry-free latent options and the output prior added since)."""
    lat, dec, az = cfg.latents, cfg.decoder, cfg.azimuth_bias
    return dict(
        embed_dim=int(cfg.embed_dim), num_latents=int(lat.N), latent_dim=int(lat.M), num_layers=int(lat.L),
        cross_heads=int(lat.cross_heads), self_heads=int(lat.self_heads), decoder_heads=int(dec.heads),
        mlp_ratio=float(lat.mlp_ratio), latent_init_std=float(lat.init_std), residual_decoder=bool(dec.residual),
        query_dim=int(dec.query_dim), query_downsample=int(dec.query_downsample),
        bev_cnn_width=int(dec.bev_cnn_width), azimuth_bias_kappa=float(az.kappa), azimuth_bias_learned=bool(az.learned),
        latent_init=str(lat.init), latent_competition=bool(lat.compete), latent_temperature=bool(lat.temperature),
        input_logit_scale=lat.logit_scale, decoder_logit_scale=dec.logit_scale, output_prior=dec.output_prior,
    )


def build(cfg, seed=0, cameras=6):
    torch.manual_seed(seed)
    return build_model(cfg, num_cameras=cameras, grid=BevGrid.from_config(cfg.grid), num_outputs=1,
                       image_size=tuple(cfg.data.image_size))


def old_way(cfg, seed=0, cameras=6):
    """The model as the hand-written builder made it: encoder, embeddings, then LaRa(**arguments)."""
    from lara.model.lara import LaRa

    torch.manual_seed(seed)
    grid = BevGrid.from_config(cfg.grid)
    q = int(cfg.decoder.query_downsample)
    encoder = instantiate(cfg.encoder)
    input_embedding = instantiate(cfg.input_emb, num_cameras=cameras)
    query_embedding = instantiate(cfg.query, grid_shape=(grid.shape[0] // q, grid.shape[1] // q))
    return LaRa(encoder=encoder, input_embedding=input_embedding, query_embedding=query_embedding, grid=grid,
                num_outputs=1, num_cameras=cameras, image_size=tuple(cfg.data.image_size), **old_lara_arguments(cfg))


# ----------------------------------------------------------------------------- conf/model/lara.yaml


@pytest.mark.parametrize("overrides", [[], PAPER, DISTINCT], ids=["default", "paper_setting2_vis0", "distinct"])
def test_the_model_node_passes_the_arguments_the_old_builder_passed(overrides):
    cfg = compose(overrides)
    arguments = instantiate(cfg.model, _partial_=True).keywords
    assert arguments == old_lara_arguments(cfg)


# The default's encoder pretraining (trainability=pretrained_residual) is not the model node's: left out here.
@pytest.mark.parametrize("overrides", [["~encoder_pretraining"], PAPER], ids=["default", "paper_setting2_vis0"])
def test_the_model_built_from_the_model_node_is_the_old_one(overrides):
    cfg = compose(overrides)
    new, old = build(cfg).state_dict(), old_way(cfg).state_dict()
    assert {k: v.shape for k, v in new.items()} == {k: v.shape for k, v in old.items()}
    assert all(torch.equal(new[k], old[k]) for k in new)  # same seed, same weights
    assert sum(v.numel() for v in new.values()) == sum(v.numel() for v in old.values())


def test_the_model_keys_stay_the_users_keys_on_the_command_line():
    cfg = compose(["experiment=tiny", "latents.N=12", "decoder.heads=4"])
    model = build(cfg)
    assert model.latents.shape == (12, 32) and model.decoder_block.attn.heads == 4


@pytest.mark.parametrize("override, message", [
    ("decoder.heads=3", r"decoder\.heads=3 does not divide decoder\.query_dim=32"),
    ("latents.cross_heads=3", r"latents\.cross_heads=3 does not divide latents\.M=32"),
    ("decoder.query_downsample=3", r"decoder\.query_downsample=3 does not divide the grid shape 20 x 20"),
    ("model.self_heads=3", r"model\.self_heads=3 does not divide latents\.M=32"),  # set on the node itself
])
def test_a_model_error_names_the_config_key(override, message):
    cfg = compose(["experiment=tiny", override])
    with pytest.raises(ValueError, match=message):
        build(cfg)


def test_a_config_saved_without_a_model_node_builds_the_same_model():
    cfg = compose(["experiment=tiny"])
    saved = OmegaConf.to_container(cfg, resolve=True)  # as checkpoints hold it (lara_config)
    del saved["model"]
    old_style = OmegaConf.create(saved)
    new, old = build(cfg).state_dict(), build(old_style).state_dict()
    assert new.keys() == old.keys() and all(torch.equal(new[k], old[k]) for k in new)


def test_a_checkpoint_of_the_old_code_loads_into_the_module():
    """state_dict keys of the code before AzimuthPrior: model.azimuth_kappa, model.azimuth_bias_scale,
    present with and without the prior; the config without `model` and with logger.kind."""
    for trainability, kappa in (("azimuth_std", 16.0), ("paper", 0.0)):
        cfg = compose(["experiment=tiny", f"trainability={trainability}"])
        saved = OmegaConf.to_container(cfg, resolve=True)
        del saved["model"]
        saved["logger"] = {"kind": "none"}
        old_cfg = OmegaConf.create(saved)
        reference = build_module(cfg, build_datamodule(cfg))
        state = {k: v for k, v in reference.state_dict().items() if not k.startswith("model.azimuth_prior.")}
        state["model.azimuth_kappa"] = torch.tensor(kappa)
        state["model.azimuth_bias_scale"] = torch.tensor(0.25)
        module = build_module(old_cfg, build_datamodule(old_cfg))
        module.load_state_dict(state, strict=True)
        prior = module.model.azimuth_prior
        if kappa:
            assert (prior.kappa.item(), prior.scale.item()) == (16.0, 0.25)
        else:
            assert prior is None


def test_a_checkpoint_with_a_prior_does_not_load_into_a_model_without_one():
    model = build(compose(["experiment=tiny", "trainability=paper"]))
    state = {**model.state_dict(), "azimuth_kappa": torch.tensor(16.0), "azimuth_bias_scale": torch.tensor(1.0)}
    with pytest.raises(RuntimeError, match="Unexpected key.*azimuth_kappa"):
        model.load_state_dict(state)


# ----------------------------------------------------------------------------- the azimuth prior


def test_the_model_holds_an_azimuth_prior_only_when_it_is_on():
    on, off = build(compose(["experiment=tiny"])), build(compose(["experiment=tiny", "trainability=paper"]))
    learned = build(compose(["experiment=tiny", "azimuth_bias.kappa=0", "azimuth_bias.learned=true"]))
    assert isinstance(on.azimuth_prior, AzimuthPrior) and on.azimuth_prior.kappa.item() == 16.0
    assert off.azimuth_prior is None
    assert isinstance(learned.azimuth_prior.kappa, torch.nn.Parameter)
    assert {k for k in on.state_dict() if "azimuth" in k} == {"azimuth_prior.kappa", "azimuth_prior.scale"}
    assert not [k for k in off.state_dict() if "azimuth" in k]


def test_the_prior_biases_have_the_attention_shapes():
    cfg = compose(["experiment=tiny"])
    prior = build(cfg, cameras=2).azimuth_prior
    intrinsics = torch.tensor([[32.0, 0, 32], [0, 32.0, 16], [0, 0, 1]]).expand(3, 2, 3, 3)
    cam_to_ego = torch.eye(4).expand(3, 2, 4, 4)
    assert prior.input_bias(intrinsics, cam_to_ego, (2, 4), 16, 0.0).shape == (3, 1, 8, 2 * 2 * 4)  # [B, 1, N, C*h*w]
    assert prior.decoder_bias().shape == (10 * 10, 8)  # [Xq*Yq, N]: a 20 x 20 grid queried 2x coarser


def fade_run(steps: int, global_steps):
    model = build(compose(["experiment=tiny"]))
    fade = AzimuthPriorFade(steps)
    module = SimpleNamespace(model=model)
    fade.setup(None, module, "fit")
    scales = []
    for step in global_steps:
        fade.on_train_batch_start(SimpleNamespace(global_step=step), module, None, 0)
        scales.append(model.azimuth_prior.scale.item())
    return scales


def test_the_fade_callback_scales_the_prior_from_1_to_0():
    assert fade_run(4, [0, 1, 2, 4, 7]) == [1.0, 0.75, 0.5, 0.0, 0.0]


def test_the_fade_is_a_run_callback_and_refuses_a_model_without_a_prior():
    cfg = compose(["experiment=tiny", "azimuth_bias.fade_steps=10"])
    assert [c.steps for c in logging_callbacks(cfg) if isinstance(c, AzimuthPriorFade)] == [10]
    assert not [c for c in logging_callbacks(compose(["experiment=tiny"])) if isinstance(c, AzimuthPriorFade)]
    module = SimpleNamespace(model=build(compose(["experiment=tiny", "trainability=paper"])))
    with pytest.raises(ValueError, match="azimuth_bias.fade_steps=10 .*azimuth_bias.kappa=0"):
        AzimuthPriorFade(10).setup(None, module, "fit")


# ----------------------------------------------------------------------------- loggers and callbacks


def test_logger_csv_and_none(tmp_path):
    logger = build_logger(compose(["experiment=tiny", "logger=csv"]), tmp_path, {})
    assert isinstance(logger, CSVLogger) and Path(logger.log_dir) == tmp_path  # metrics.csv in the run dir
    assert build_logger(compose(["experiment=tiny", "logger=none"]), tmp_path, {}) is False
    assert not [c for c in logging_callbacks(compose(["experiment=tiny"])) if isinstance(c, LearningRateMonitor)]


def test_logger_wandb_gets_the_run_name_group_and_tags(tmp_path):
    cfg = compose(["logger=wandb", "logger.mode=disabled", "sweep_name=s", "logger.tags=[mine]"])
    cfg.data.cache_dir = None  # its default needs Hydra's runtime; the W&B config holds the resolved config
    cfg.encoder_pretraining.cache_dir = str(tmp_path)  # the same
    logger = build_logger(cfg, tmp_path, {"input_emb": "rays"})
    assert isinstance(logger, WandbLogger)
    init = logger._wandb_init
    assert (init["group"], init["dir"], init["mode"], init["project"]) == ("s", str(tmp_path), "disabled", "lara-lab")
    assert "input_emb=rays" in init["tags"] and "mine" in init["tags"] and "N=128" in init["tags"]
    with pytest.raises(ValueError, match="logger.mode must be offline, online or disabled, got 'on'"):
        build_logger(compose(["logger=wandb", "logger.mode=on"]), tmp_path, {})


def test_logger_tensorboard(tmp_path):
    cfg = compose(["experiment=tiny", "logger=tensorboard"])
    try:
        import tensorboard  # noqa: F401
    except ImportError:  # not in the venv: the user is told what to install
        from hydra.errors import InstantiationException

        with pytest.raises(InstantiationException, match="(?s)TensorBoardLogger.*Neither `tensorboard`.*pip install"):
            build_logger(cfg, tmp_path, {})
        return
    logger = build_logger(cfg, tmp_path, {})
    assert Path(logger.log_dir) == tmp_path / "tensorboard"


def test_an_extra_callback_from_the_command_line():
    cfg = compose(["experiment=tiny", "+callbacks.extra.stop._target_=lightning.pytorch.callbacks.EarlyStopping",
                   "+callbacks.extra.stop.monitor=val/iou", "+callbacks.extra.stop.mode=max"])
    stops = [c for c in logging_callbacks(cfg) if isinstance(c, EarlyStopping)]
    assert len(stops) == 1 and stops[0].monitor == "val/iou" and stops[0].mode == "max"
    bad = compose(["experiment=tiny", "+callbacks.extra.x._target_=collections.OrderedDict"])
    with pytest.raises(TypeError, match="callbacks.extra.x._target_='collections.OrderedDict' must build a Lightning"):
        logging_callbacks(bad)


def test_the_logging_callbacks_are_built_from_their_config_nodes():
    cfg = compose(["experiment=tiny", "logger=csv", "callbacks.bev_examples.every_n_val=3",
                   "callbacks.learning_rate.logging_interval=epoch"])
    built = {type(c).__name__: c for c in logging_callbacks(cfg)}
    assert set(built) == {"BevExampleImages", "BestValSummary", "LearningRateMonitor"}
    assert built["BevExampleImages"].every_n_val == 3 and built["LearningRateMonitor"].logging_interval == "epoch"
    left_out = {type(c).__name__ for c in logging_callbacks(compose(["experiment=tiny", "logger=csv",
                                                                      "~callbacks.best_summary"]))}
    assert left_out == {"BevExampleImages", "LearningRateMonitor"}


class _MyPictures(BevExampleImages):
    pass


def test_a_logging_callback_target_must_build_its_class_or_a_subclass():
    cfg = compose(["experiment=tiny", f"callbacks.bev_examples._target_={__name__}._MyPictures"])
    assert [c for c in logging_callbacks(cfg) if type(c) is _MyPictures]
    bad = compose(["experiment=tiny", "callbacks.best_summary._target_=lightning.pytorch.callbacks.EarlyStopping",
                   "+callbacks.best_summary.monitor=val/iou"])
    with pytest.raises(TypeError, match=r"callbacks.best_summary._target_='lightning.pytorch.callbacks.EarlyStopping' "
                                        r"must build a lara.training.callbacks.BestValSummary .*callbacks.extra"):
        logging_callbacks(bad)


def test_a_callback_outside_the_known_names_is_refused_and_pointed_to_extra():
    cfg = compose(["experiment=tiny", "+callbacks.stop._target_=lightning.pytorch.callbacks.EarlyStopping"])
    with pytest.raises(ValueError, match="callbacks.stop: not a callback of this config .*callbacks.extra.stop"):
        logging_callbacks(cfg)
    assert any(line.startswith("callbacks.stop=") and "callbacks.extra.stop" in line for line in config_problems(cfg))


# ----------------------------------------------------------------------------- conf/debug


class CountingTrainer(L.Trainer):
    """A Trainer subclass a user names in trainer._target_, with an argument of its own."""

    def __init__(self, *args, milestones=(), **kwargs):
        self.milestones = milestones
        super().__init__(*args, **kwargs)


def test_the_trainer_is_built_from_its_target_and_a_non_trainer_is_refused_by_name():
    cfg = compose(["trainer.max_steps=7", f"trainer._target_={__name__}.CountingTrainer", "+trainer.milestones=[2,5]"])
    callback = EarlyStopping(monitor="val/iou", mode="max")
    trainer = build_trainer(cfg, logger=False, callbacks=[callback], max_time={"minutes": 0.5})
    assert type(trainer) is CountingTrainer and trainer.max_steps == 7
    assert type(trainer.milestones) is list and trainer.milestones == [2, 5]  # plain containers, not config nodes
    assert any(c is callback for c in trainer.callbacks)  # the run's own objects, not copies
    # A run-time dict reaches Lightning as a dict (max_minutes' budget), not as a config node.
    timer = next(c for c in trainer.callbacks if isinstance(c, Timer))
    assert timer._duration == 30.0
    with pytest.raises(TypeError, match=r"trainer._target_='torch.nn.Linear' must name lightning.Trainer"):
        build_trainer(compose(["trainer._target_=torch.nn.Linear"]), logger=False)
    with pytest.raises(ValueError, match=r"trainer._target_='no.such.Trainer' cannot be imported"):
        build_trainer(compose(["trainer._target_=no.such.Trainer"]), logger=False)


@pytest.mark.parametrize("debug, key, value", [
    ("fast_dev_run", "fast_dev_run", True), ("overfit", "overfit_batches", 1),
    ("limit", "limit_train_batches", 20), ("profiler", "profiler", "simple"),
])
def test_debug_configs_compose_into_a_trainer(debug, key, value):
    cfg = compose([f"debug={debug}"])
    assert cfg.trainer[key] == value and cfg.data.cache_dir is None
    trainer = build_trainer(cfg, logger=False, enable_checkpointing=False)
    if debug == "fast_dev_run":
        assert trainer.fast_dev_run and cfg.logger._target_ is None
    if debug == "overfit":
        assert trainer.overfit_batches == 1


def test_debug_fast_dev_run_fits_one_batch(in_tmp):
    from lara.training.run import train

    cfg = compose(["experiment=tiny", "debug=fast_dev_run", "logger=csv"])
    record = train(cfg)
    assert record.status == "ok" and record.global_step == 1
    assert not (in_tmp / "checkpoints" / "last.ckpt").exists()  # fast_dev_run writes no checkpoint
