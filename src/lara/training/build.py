"""Builders: config -> datamodule, model, LightningModule, loggers, callbacks, Trainer."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from lara.data.datamodule import BevDataModule
from lara.geometry import BevGrid
from lara.model.lara import LaRa
from lara.training.module import BevSegmentationModule

log = logging.getLogger(__name__)


def build_datamodule(cfg: DictConfig) -> BevDataModule:
    dm = instantiate(cfg.data, _convert_="all")
    if not isinstance(dm, BevDataModule):
        raise TypeError(f"data._target_ must build a lara.data.datamodule.BevDataModule, got {type(dm).__name__}")
    return dm


def build_model(cfg: DictConfig, *, num_cameras: int, grid: BevGrid, num_outputs: int, image_size) -> LaRa:
    """The LaRa nn.Module of a config, for a rig of `num_cameras` and a BEV `grid`."""
    q = int(cfg.decoder.query_downsample)
    nx, ny = grid.shape
    if q < 1 or nx % q or ny % q:
        raise ValueError(f"decoder.query_downsample={q} must divide the grid shape {grid.shape}")
    encoder_cfg = cfg.encoder
    if cfg.get("encoder_pretraining") is not None:
        # trainability=pretrained_encoder: the encoder src/pretrain_encoder.py cached for these settings.
        from lara.training.pretrain_encoder import find_checkpoint

        encoder_cfg = {**OmegaConf.to_container(cfg.encoder, resolve=True),
                       "checkpoint": str(find_checkpoint(cfg.encoder, cfg.encoder_pretraining))}
    encoder = instantiate(encoder_cfg)
    input_embedding = instantiate(cfg.input_emb, num_cameras=num_cameras)
    query_embedding = instantiate(cfg.query, grid_shape=(nx // q, ny // q))
    lat, dec, az = cfg.latents, cfg.decoder, cfg.azimuth_bias
    return LaRa(
        encoder=encoder,
        input_embedding=input_embedding,
        query_embedding=query_embedding,
        grid=grid,
        num_outputs=num_outputs,
        embed_dim=int(cfg.embed_dim),
        num_latents=int(lat.N),
        latent_dim=int(lat.M),
        num_layers=int(lat.L),
        cross_heads=int(lat.cross_heads),
        self_heads=int(lat.self_heads),
        decoder_heads=int(dec.heads),
        mlp_ratio=float(lat.mlp_ratio),
        latent_init_std=float(lat.init_std),
        residual_decoder=bool(dec.residual),
        query_dim=int(dec.query_dim),
        query_downsample=q,
        bev_cnn_width=int(dec.bev_cnn_width),
        azimuth_bias_kappa=float(az.kappa),
        azimuth_bias_learned=bool(az.learned),
        latent_init=str(lat.init),
        latent_competition=bool(lat.compete),
        latent_temperature=bool(lat.temperature),
        num_cameras=num_cameras,
        image_size=tuple(image_size),
    )


def build_module(cfg: DictConfig, dm: BevDataModule) -> BevSegmentationModule:
    model = build_model(
        cfg, num_cameras=dm.num_cameras, grid=dm.grid, num_outputs=len(dm.tasks), image_size=dm.image_size
    )
    return BevSegmentationModule(
        model=model,
        tasks=dm.tasks,
        grid=dm.grid,
        pos_weight=cfg.optim.pos_weight,
        lr=cfg.optim.lr,
        weight_decay=cfg.optim.weight_decay,
        scheduler=cfg.scheduler.name,
        warmup_steps=cfg.scheduler.warmup_steps,
        step_size_epochs=cfg.scheduler.step_size_epochs,
        gamma=cfg.scheduler.gamma,
        distance_bands=[tuple(b) for b in cfg.metrics.distance_bands],
        azimuth_fade_steps=cfg.azimuth_bias.fade_steps,
    )


def run_tags(cfg: DictConfig, choices: dict) -> list[str]:
    """W&B tags: the embedding choices and N / M / L, so runs filter by ablation."""
    return [
        f"input_emb={choices.get('input_emb')}",
        f"query={choices.get('query')}",
        f"N={cfg.latents.N}",
        f"M={cfg.latents.M}",
        f"L={cfg.latents.L}",
        f"data={choices.get('data')}",
        f"grid={choices.get('grid')}",
    ] + [str(t) for t in cfg.logger.get("tags", [])]


# Config groups that tell single runs apart (shown in the run name when chosen).
NAME_GROUPS = ("experiment", "trainability", "input_emb", "query")


def run_name(cfg: DictConfig, choices: dict, override_dirname: str | None = None) -> str:
    """The W&B run name: a sweep point's Hydra override dirname (`input_emb=rays,seed=0`, the
    name of its multirun folder; the sweep is the run's group), or for a single run its name
    and group choices followed by its command-line overrides (`lara:input_emb=rays,query=coords,latents.N=64`).
    """
    if override_dirname is None:
        from hydra.core.hydra_config import HydraConfig

        override_dirname = HydraConfig.get().job.override_dirname if HydraConfig.initialized() else ""
    if cfg.sweep_name:
        return override_dirname or str(cfg.name)
    overridden = {o.split("=", 1)[0] for o in override_dirname.split(",") if "=" in o}
    shown = [f"{g}={choices[g]}" for g in NAME_GROUPS if choices.get(g) is not None and g not in overridden]
    return f"{cfg.name}:" + ",".join(shown + ([override_dirname] if override_dirname else []))


# Prefixes of the keys the training logs; each is plotted against Lightning's step.
LOGGED_PREFIXES = ("train/", "val/", "test/", "lr-")


def build_logger(cfg: DictConfig, output_dir: Path, choices: dict):
    kind = cfg.logger.kind
    if kind == "none":
        return False
    if kind == "csv":
        return L.pytorch.loggers.CSVLogger(save_dir=str(output_dir), name="", version="")
    if kind == "wandb":
        from lightning.pytorch.loggers import WandbLogger

        mode = cfg.logger.mode
        if mode not in ("offline", "online", "disabled"):
            raise ValueError(f"logger.mode must be offline, online or disabled, got {mode!r}")
        logger = WandbLogger(
            project=cfg.logger.project,
            entity=cfg.logger.entity,
            name=run_name(cfg, choices),
            group=cfg.sweep_name or None,
            tags=run_tags(cfg, choices),
            save_dir=str(output_dir),
            mode=mode,
            log_model=cfg.logger.log_model,
        )
        logger.experiment.config.update(
            {"config": OmegaConf.to_container(cfg, resolve=True), "choices": choices}, allow_val_change=True
        )
        # The x axis of every curve is Lightning's step (WandbLogger logs it with each row), not
        # W&B's count of log calls. The summary of a logged key is its last value; the best
        # validation goes to plain `best/...` summary keys (lara.training.callbacks.BestValSummary).
        for prefix in LOGGED_PREFIXES:
            logger.experiment.define_metric(f"{prefix}*", step_metric="trainer/global_step")
        return logger
    raise ValueError(f"logger.kind must be wandb, csv or none, got {kind!r}")


def trainer_kwargs(cfg: DictConfig) -> dict:
    t = OmegaConf.to_container(cfg.trainer, resolve=True)
    if t.get("precision") is None:
        t["precision"] = "bf16-mixed" if torch.cuda.is_available() and t["accelerator"] in ("auto", "gpu", "cuda") else 32
    if t["accelerator"] in ("gpu", "cuda") and not torch.cuda.is_available():
        raise RuntimeError(
            f"trainer.accelerator={t['accelerator']} but no GPU is visible; use trainer=cpu or trainer=default"
        )
    for key in ("limit_train_batches", "limit_val_batches", "limit_test_batches", "val_check_interval"):
        if t.get(key) is None:
            t.pop(key, None)
    return t
