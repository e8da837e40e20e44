"""Builders: config -> datamodule, model, LightningModule, loggers, callbacks, Trainer."""

from __future__ import annotations

import copy
import logging
import re
from pathlib import Path

import lightning as L
import torch
from hydra.utils import get_class, instantiate
from lightning.pytorch.loggers import WandbLogger
from omegaconf import DictConfig, OmegaConf, open_dict

from lara.atomic import file_sha256, read_json
from lara.config_checks import user_key
from lara.data.datamodule import BevDataModule
from lara.embeddings.input import InputEmbedding
from lara.embeddings.query import QueryEmbedding
from lara.geometry import BevGrid
from lara.model.lara import query_grid_shape
from lara.model_keys import EMBEDDING_GROUPS, LARA_TARGET, model_target, without_lara_keys
from lara.paths import CONF_DIR
from lara.records import IMPLICIT_VALUES
from lara.training.module import BevSegmentationModule
from lara.training.total_batch import accumulate_grad_batches

log = logging.getLogger(__name__)

# conf/model/lara.yaml: the model node of configs saved before the config had one (they hold the
# keys it interpolates).
MODEL_CONF = CONF_DIR / "model" / "lara.yaml"


def build_datamodule(cfg: DictConfig) -> BevDataModule:
    # the run's seed fixes every epoch's training order (EpochShuffle), as it does under DDP
    # (Lightning's DistributedSampler is seeded by seed_everything's seed)
    dm = instantiate(cfg.data, _convert_="all", shuffle_seed=int(cfg.seed))
    if not isinstance(dm, BevDataModule):
        raise TypeError(f"data._target_ must build a lara.data.datamodule.BevDataModule, got {type(dm).__name__}")
    return dm


def build_model(cfg: DictConfig, *, num_cameras: int, grid: BevGrid, num_outputs: int, image_size) -> torch.nn.Module:
    """The model of `cfg.model` (conf/model/: lara, lift_splat, cvt, simple_bev), for a rig of
    `num_cameras` and a BEV `grid`.

    The encoder comes from its group, and for LaRa the input and query embeddings from theirs;
    the arguments that depend on the data (grid, num_outputs, num_cameras, image_size) are passed
    in. A ValueError of the model names its argument; it is raised again naming the config key
    that argument comes from.
    """
    cfg = with_model_node(cfg)
    data = {"num_cameras": num_cameras, "grid": grid, "num_outputs": num_outputs, "image_size": tuple(image_size)}
    encoder_cfg = cfg.encoder
    if cfg.get("encoder_pretraining") is not None:
        # trainability=pretrained_encoder: the encoder src/pretrain_encoder.py cached for these
        # settings, pretrained first when the cache has none.
        from lara.training.pretrain_encoder import checkpoint_path, ensure_checkpoint

        if not checkpoint_path(cfg.encoder, cfg.encoder_pretraining).is_file():
            # The model's own checks before minutes of pretraining: a config its constructor refuses is
            # refused now. Built on a forked RNG and thrown away, so the real model's init is unchanged.
            with torch.random.fork_rng(devices=[]):
                _build_model(cfg, cfg.encoder, **data)
        encoder_cfg = {**OmegaConf.to_container(cfg.encoder, resolve=True),
                       "checkpoint": str(ensure_checkpoint(cfg.encoder, cfg.encoder_pretraining))}
    return _build_model(cfg, encoder_cfg, **data)


def encoder_weights_file(cfg: DictConfig) -> dict | None:
    """The file build_model loaded the encoder's weights from, named by its content: {"path", "sha256"},
    and for the recipe's pretrained encoder how that file was made ("eval_mask_iou", "threads", from
    the record pretraining keeps beside it). Two machines pretrain different files from the same
    settings (the sums' order depends on the CPU and the thread count), so the settings alone do not
    say which weights a run started from. None: timm's own weights or a random start.
    Call it after build_model: the recipe's file exists then."""
    if cfg.get("encoder_pretraining") is not None:
        from lara.training.pretrain_encoder import checkpoint_path

        path = checkpoint_path(cfg.encoder, cfg.encoder_pretraining)
        made = read_json(path.with_suffix(".json")) or {}
        return {"path": str(path), "sha256": file_sha256(path),
                "eval_mask_iou": made.get("eval_mask_iou"), "threads": made.get("threads")}
    checkpoint = cfg.encoder.get("checkpoint")
    return None if not checkpoint else {"path": str(checkpoint), "sha256": file_sha256(Path(checkpoint).expanduser())}


def _build_model(cfg: DictConfig, encoder_cfg, *, num_cameras: int, grid: BevGrid, num_outputs: int,
                 image_size: tuple) -> torch.nn.Module:
    try:
        parts = {"encoder": instantiate(encoder_cfg)}
        if model_target(cfg) == LARA_TARGET:
            parts["input_embedding"] = build_input_embedding(cfg.input_emb, num_cameras)
            parts["query_embedding"] = instantiate(
                cfg.query, grid_shape=query_grid_shape(grid.shape, int(cfg.model.query_downsample)))
            for group, key, base in (("input_emb", "input_embedding", InputEmbedding),
                                     ("query", "query_embedding", QueryEmbedding)):
                if not isinstance(parts[key], base):
                    raise TypeError(f"{group}._target_={cfg[group].get('_target_')!r} built a "
                                    f"{type(parts[key]).__name__}, not a {base.__module__}.{base.__name__} "
                                    f"(what {EMBEDDING_GROUPS[group]} must be)")
        model = instantiate(cfg.model, _partial_=True)
        return model(**parts, grid=grid, num_outputs=num_outputs, num_cameras=num_cameras, image_size=image_size)
    except ValueError as e:
        message = with_config_keys(str(e), cfg.model)
        if message == str(e):
            raise
        raise ValueError(message) from e


def build_input_embedding(node, num_cameras: int):
    """The input embedding of an `input_emb` node; a composite's `parts.<name>` nodes (each an
    option's own config) are built first, for the same rig, and given to it as modules."""
    node = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    if node.get("parts") is None:
        return instantiate(node, num_cameras=num_cameras)
    parts = {name: build_input_embedding(part, num_cameras) for name, part in node.pop("parts").items()}
    # Partial, then called: the built parts reach the constructor as they are.
    return instantiate(node, _partial_=True)(parts=parts, num_cameras=num_cameras)


def with_model_node(cfg: DictConfig) -> DictConfig:
    """cfg, given conf/model/lara.yaml as its `model` when it has none (a config saved without one)."""
    if "model" in cfg:
        return cfg
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.model = OmegaConf.load(MODEL_CONF)  # its ${latents.N}, ... resolve against cfg
    return cfg


def with_config_keys(message: str, model_cfg: DictConfig) -> str:
    """A model error with each `argument=` replaced by the config key that sets it.

    `decoder_heads=3 does not divide query_dim=64` -> `decoder.heads=3 does not divide
    decoder.query_dim=64`: an argument set by an interpolation `${key}` is named by that key,
    any other by `model.<argument>`.
    """
    keys = {arg: user_key(value) or f"model.{arg}"
            for arg, value in OmegaConf.to_container(model_cfg, resolve=False).items() if arg != "_target_"}
    return re.sub(r"\b(\w+)=", lambda m: f"{keys.get(m.group(1), m.group(1))}=", message)


def build_module(cfg: DictConfig, dm: BevDataModule) -> BevSegmentationModule:
    model = build_model(
        cfg, num_cameras=dm.num_cameras, grid=dm.grid, num_outputs=len(dm.tasks), image_size=dm.image_size
    )
    if cfg.get("compile"):  # configs saved before the key: eager
        # torch.compile in place (nn.Module.compile): the state dict keeps its keys, so a checkpoint
        # loads into an eager or a compiled model alike. The first step compiles.
        model.compile()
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
        hold_fraction=cfg.scheduler.get("hold_fraction") or 0.0,
        one_cycle=OmegaConf.to_container(cfg.scheduler.one_cycle) if cfg.scheduler.get("one_cycle") else None,
        encoder_lr_scale=cfg.optim.get("encoder_lr_scale") or 1.0,  # null (configs saved before it): one rate
        distance_bands=[tuple(b) for b in cfg.metrics.distance_bands],
        best_without_prior=int(OmegaConf.select(cfg, "azimuth_bias.fade_steps", default=0) or 0) > 0
        and model_target(cfg) == LARA_TARGET,
    )


def run_tags(cfg: DictConfig, choices: dict) -> list[str]:
    """W&B tags: the model, and for LaRa the embedding choices and N / M / L, so runs filter by ablation."""
    lara = [
        f"input_emb={choices.get('input_emb')}",
        f"query={choices.get('query')}",
        f"N={cfg.latents.N}",
        f"M={cfg.latents.M}",
        f"L={cfg.latents.L}",
    ] if model_target(cfg) == LARA_TARGET else []
    return [f"model={choices.get('model') or 'lara'}"] + lara + [
        f"data={choices.get('data')}",
        f"grid={choices.get('grid')}",
    ] + [str(t) for t in cfg.logger.get("tags", [])]


# Config groups that tell single runs apart (shown in the run name when chosen).
NAME_GROUPS = ("experiment", "model", "trainability", "input_emb", "query")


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
    lara = model_target(cfg) == LARA_TARGET
    skip = {"model"} if lara else set(EMBEDDING_GROUPS)  # model=lara is the default; a baseline has no embeddings
    shown = [f"{g}={choices[g]}" for g in NAME_GROUPS
             if choices.get(g) is not None and g not in overridden and g not in skip]
    return f"{cfg.name}:" + ",".join(shown + ([override_dirname] if override_dirname else []))


# Prefixes of the keys the training logs; each is plotted against Lightning's step.
LOGGED_PREFIXES = ("train/", "val/", "test/", "lr-")


def build_logger(cfg: DictConfig, output_dir: Path, choices: dict):
    """The Lightning logger of `cfg.logger` (conf/logger/), writing under the run's output_dir.

    `_target_: null` (logger=none) is no logger. A W&B logger also gets the run's name, group and
    tags, the resolved config, and Lightning's step as the x axis of every logged key.
    """
    target = cfg.logger.get("_target_")
    if target is None:
        return False
    kwargs = {} if cfg.logger.get("save_dir") else {"save_dir": str(output_dir)}
    wandb = issubclass(get_class(target), WandbLogger)
    if wandb:
        mode = cfg.logger.mode
        if mode not in ("offline", "online", "disabled"):
            raise ValueError(f"logger.mode must be offline, online or disabled, got {mode!r}")
        kwargs.update(name=run_name(cfg, choices), group=cfg.sweep_name or None, tags=run_tags(cfg, choices),
                      **wandb_run_id(output_dir))
    logger = instantiate(cfg.logger, **kwargs)
    if wandb:
        logger.experiment.config.update(
            {"config": without_lara_keys(OmegaConf.to_container(cfg, resolve=True)), "choices": choices},
            allow_val_change=True
        )
        # The x axis of every curve is Lightning's step (WandbLogger logs it with each row), not
        # W&B's count of log calls. The summary of a logged key is its last value; the best
        # validation goes to plain `best/...` summary keys (lara.training.callbacks.BestValSummary).
        for prefix in LOGGED_PREFIXES:
            logger.experiment.define_metric(f"{prefix}*", step_metric="trainer/global_step")
    return logger


WANDB_ID_FILE = "wandb_run_id"


def wandb_run_id(output_dir: Path) -> dict:
    """WandbLogger's id (and resume) of the run in output_dir: the id kept in <run dir>/wandb_run_id.

    A continued run finds the file and continues the same W&B run (resume="allow"), so its
    curves are not split in two; a new run (a re-run sets the old file aside with its checkpoints,
    lara.training.resume) gets a new id, written there by global rank zero.
    """
    from lightning.pytorch.utilities import rank_zero_only

    path = output_dir / WANDB_ID_FILE
    if path.is_file():
        return {"id": path.read_text().strip(), "resume": "allow"}
    from wandb.sdk.lib.runid import generate_id  # wandb 0.31 has no wandb.util.generate_id

    run_id = generate_id()
    if rank_zero_only.rank == 0:
        output_dir.mkdir(parents=True, exist_ok=True)
        path.write_text(run_id + "\n")
    return {"id": run_id}


# What a trainer node without a `_target_` builds (configs and records saved before it had one).
TRAINER_TARGET = IMPLICIT_VALUES["trainer._target_"]


def build_trainer(cfg: DictConfig, **runtime) -> L.Trainer:
    """The Trainer of `cfg.trainer` (conf/trainer/), built by Hydra's instantiate with the arguments
    that only exist at run time (logger, callbacks, default_root_dir, max_time, ...) in `runtime`.

    `trainer._target_` may name a subclass of lightning.Trainer; anything else is refused by name.
    """
    t = OmegaConf.to_container(cfg.trainer, resolve=True)
    t.setdefault("_target_", TRAINER_TARGET)
    if t.get("precision") is None:
        t["precision"] = "bf16-mixed" if torch.cuda.is_available() and t["accelerator"] in ("auto", "gpu", "cuda") else 32
    if t["accelerator"] in ("gpu", "cuda") and not torch.cuda.is_available():
        raise RuntimeError(
            f"trainer.accelerator={t['accelerator']} but no GPU is visible; use trainer=cpu or trainer=default"
        )
    if cfg.data.get("total_batch") is not None:  # data.total_batch, reached by accumulation
        t["accumulate_grad_batches"] = accumulate_grad_batches(cfg)
    try:
        cls = get_class(t["_target_"])
    except Exception as err:  # noqa: BLE001 - Hydra raises ImportError or ValueError
        raise ValueError(f"trainer._target_={t['_target_']!r} cannot be imported: {err}") from None
    if not (isinstance(cls, type) and issubclass(cls, L.Trainer)):
        raise TypeError(f"trainer._target_={t['_target_']!r} must name lightning.Trainer or a subclass of it")
    # Partial, then called: the run-time objects reach the constructor as they are (passed through
    # instantiate they would become OmegaConf nodes, e.g. a max_time dict that Lightning cannot read).
    return instantiate(t, _partial_=True, _convert_="all")(**runtime)
