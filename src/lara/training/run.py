"""Entry points behind src/train.py and src/eval.py: one run, its metrics.json, its summary.

A run never loses its outcome: metrics.json is written with status "running" at the start and
"ok" or "failed" (with the error) at the end. In a Hydra multirun a failed point returns
normally so the sweep goes on; a single run re-raises.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import shutil
import time
import traceback
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from lara.training.build import build_datamodule, build_logger, build_module, trainer_kwargs
from lara.training.callbacks import BevExampleImages
from lara.training.recipe import recipe_differences
from lara.training.total_batch import log_total_batch

log = logging.getLogger(__name__)

HPARAM_KEYS = (
    "latents.N", "latents.M", "latents.L", "seed", "azimuth_bias.kappa", "latents.init_std",
    "decoder.residual", "data.min_visibility",
)
# Config keys that cannot change a run's result: a finished sweep point whose recorded config
# differs from the current one only in these is still finished.
RESULT_NEUTRAL_KEYS = (
    "name", "sweep_name", "logger", "trainer.enable_progress_bar", "data.cache_dir", "data.dataroot",
    "data.render_processes", "data.num_workers", "resume_finished", "max_minutes", "callbacks",
)


# ----------------------------------------------------------------------------- hydra context


def hydra_context() -> tuple[Path, dict, list[str], bool]:
    """(output dir, group choices, overrides, is_multirun) of the current Hydra job."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return Path.cwd(), {}, [], False
    hc = HydraConfig.get()
    choices = {k: v for k, v in hc.runtime.choices.items() if not k.startswith("hydra/")}
    return Path(hc.runtime.output_dir), choices, list(hc.overrides.task), hc.mode == RunMode.MULTIRUN


def select(cfg, key):
    return OmegaConf.select(cfg, key, default=None)


def write_json(path: Path, record: dict) -> None:
    """Atomic write: a crash never leaves a half-written metrics.json."""
    if rank_zero_only.rank != 0:
        return
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2, default=str))
    os.replace(tmp, path)


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def result_config(cfg: DictConfig) -> dict:
    """The run's resolved config as flat dotted keys, without RESULT_NEUTRAL_KEYS."""
    cfg = copy.deepcopy(cfg)
    OmegaConf.set_struct(cfg, False)
    for key in RESULT_NEUTRAL_KEYS:  # dropped before resolving: some (cache_dir) need Hydra's runtime
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if isinstance(node, DictConfig) and leaf in node:
            node.pop(leaf)
    flat = {}

    def walk(prefix: str, value) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = value

    walk("", OmegaConf.to_container(cfg, resolve=True))
    return json.loads(json.dumps(flat, default=str))  # as metrics.json will hold it


def config_changes(recorded: dict, current: dict) -> list[str]:
    """'key: old -> new' for every key whose value differs between two result_config()s."""
    changes = []
    for key in sorted(set(recorded) | set(current)):
        old = repr(recorded[key]) if key in recorded else "(unset)"
        new = repr(current[key]) if key in current else "(unset)"
        if old != new:
            changes.append(f"{key}: {old} -> {new}")
    return changes


def check_checkpoint(path) -> Path:
    """A missing or unreadable checkpoint is named before any work starts."""
    return load_checkpoint(path)[0]


def load_checkpoint(path) -> tuple[Path, dict]:
    """(path, loaded checkpoint), with check_checkpoint's errors."""
    p = Path(str(path)).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"ckpt_path: no checkpoint file at {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # corrupt, truncated or not a torch file
        raise ValueError(f"ckpt_path: {p} is not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ValueError(f"ckpt_path: {p} is not a Lightning checkpoint (no state_dict)")
    return p, ckpt


# ----------------------------------------------------------------------------- training


def set_aside_old_checkpoints(output_dir: Path, cfg: DictConfig) -> None:
    """A sweep point run again from scratch moves its old checkpoints/ to checkpoints.previous/.

    Left in place, the old files would sit beside the new ones (Lightning names the new
    last.ckpt `last-v1.ckpt`, and the old best keeps its name), so `eval.py ckpt_path=.../last.ckpt`
    would read the old run. One previous generation is kept; resuming (`ckpt_path=`) moves nothing.
    """
    old = output_dir / "checkpoints"
    if cfg.ckpt_path or not old.is_dir() or not any(old.iterdir()):
        return
    if rank_zero_only.rank != 0:  # as write_json: only global rank 0 touches the run dir
        return
    aside = output_dir / "checkpoints.previous"
    if aside.exists():
        shutil.rmtree(aside)
    old.rename(aside)
    log.warning("moved the checkpoints of this point's previous run to %s", aside)


def train(cfg: DictConfig) -> dict:
    output_dir, choices, overrides, multirun = hydra_context()
    output_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = output_dir / "metrics.json"
    previous = read_json(metrics_path)
    config = result_config(cfg)
    if multirun and cfg.resume_finished and previous and previous.get("status") == "ok":
        recorded = previous.get("config")
        if recorded is None:  # written before metrics.json recorded the config
            log.warning("skipping %s: it already finished, but its config was not recorded so it cannot be "
                        "checked against this one; resume_finished=false reruns it", output_dir)
            return previous
        changes = config_changes(recorded, config)
        if not changes:
            log.info("skipping %s: it already finished (status ok); resume_finished=false reruns it", output_dir)
            return previous
        log.warning("re-running %s: its finished result was made with another config (%s)",
                    output_dir, "; ".join(changes[:5]) + (f"; and {len(changes) - 5} more" if len(changes) > 5 else ""))

    record = {
        "status": "running",
        "error": None,
        "overrides": overrides,
        "sweep_name": cfg.sweep_name,
        "choices": {k: choices.get(k) for k in ("data", "grid", "encoder", "input_emb", "query", "experiment", "trainer")},
        "hparams": {k: select(cfg, k) for k in HPARAM_KEYS},
        "config": config,  # what resume compares before skipping a finished point
        "best": None,
        "final": None,
        "test": None,
        "num_params": None,
        "total_batch": None,  # per device x devices x nodes x accumulation, set when the Trainer exists
        "recipe_differences": recipe_differences(cfg, choices.get("experiment")),  # None: not a paper experiment
        "train_samples_per_s": None,
        "wall_time_s": None,
        "global_step": 0,
        "epochs": 0,
        "output_dir": str(output_dir.resolve()),
    }
    write_json(metrics_path, record)
    set_aside_old_checkpoints(output_dir, cfg)
    start = time.time()
    try:
        record.update(_fit(cfg, output_dir, choices, record))
        record["status"] = "ok"
    except BaseException as e:  # noqa: BLE001 - recorded, then re-raised or returned
        record["status"] = "failed"
        record["error"] = f"{type(e).__name__}: {e}\n{traceback.format_exc()}"
        record["wall_time_s"] = time.time() - start
        write_json(metrics_path, record)
        log.error("run failed: %s (recorded in %s)", e, metrics_path)
        if multirun and isinstance(e, Exception):
            return record
        raise
    finally:
        _finish_wandb()
    record["wall_time_s"] = time.time() - start
    write_json(metrics_path, record)
    if rank_zero_only.rank == 0:
        print_summary(record, title=f"{cfg.name}: {output_dir}")
    return record


def _finish_wandb():
    try:
        import wandb

        if wandb.run is not None:
            wandb.finish()
    except Exception:  # noqa: BLE001 - wandb missing or already closed
        pass


def checkpoint_callbacks(ckpt_dir: Path) -> tuple[ModelCheckpoint, ModelCheckpoint]:
    """best-{epoch}-{step}.ckpt (best val/iou) and last.ckpt (rewritten at every validation).

    Lightning's save_last=True rewrites last.ckpt only when a new best is saved, so after the
    best validation it would lag behind the run; a second callback without a monitor keeps it
    current. _fit() also saves it once more when fit ends.
    """
    best = ModelCheckpoint(dirpath=str(ckpt_dir), filename="best-{epoch}-{step}", monitor="val/iou", mode="max")
    latest = ModelCheckpoint(dirpath=str(ckpt_dir), filename="last", enable_version_counter=False)
    return best, latest


def _fit(cfg: DictConfig, output_dir: Path, choices: dict, record: dict) -> dict:
    L.seed_everything(int(cfg.seed), workers=True)
    torch.set_float32_matmul_precision(cfg.matmul_precision)
    ckpt_path = check_checkpoint(cfg.ckpt_path) if cfg.ckpt_path else None
    dm = build_datamodule(cfg)
    if cfg.fail_for_test:
        raise RuntimeError("fail_for_test")
    module = build_module(cfg, dm)
    module.run_config = OmegaConf.to_container(cfg, resolve=True)
    module.run_choices = choices
    record["num_params"] = sum(p.numel() for p in module.model.parameters())

    ckpt_dir = output_dir / "checkpoints"
    checkpoint, latest = checkpoint_callbacks(ckpt_dir)
    callbacks = [checkpoint, latest, BevExampleImages(dm.cameras, cfg.callbacks.image_every_n_val)]
    logger = build_logger(cfg, output_dir, choices)
    kwargs = trainer_kwargs(cfg)
    if cfg.max_minutes:
        kwargs["max_time"] = {"minutes": float(cfg.max_minutes)}
    trainer = L.Trainer(**kwargs, logger=logger, callbacks=callbacks, default_root_dir=str(output_dir))
    record["total_batch"] = log_total_batch(trainer, dm.batch_size, log)

    fit_start = time.time()
    trainer.fit(module, datamodule=dm, ckpt_path=str(ckpt_path) if ckpt_path else None, weights_only=False)
    fit_time = time.time() - fit_start
    last_path = ckpt_dir / "last.ckpt"
    if not trainer.fast_dev_run:
        trainer.save_checkpoint(last_path)  # the end state, also when max_minutes stopped fit mid-epoch
    # A time budget can stop mid-epoch: validate the final weights so "final" is the end state.
    if not trainer.fast_dev_run and (not module.history or module.history[-1]["step"] != trainer.global_step):
        trainer.validate(module, datamodule=dm, verbose=False)

    out = {
        "global_step": int(trainer.global_step),
        "epochs": int(trainer.current_epoch),
        "train_samples_per_s": trainer.global_step * record["total_batch"] / max(fit_time, 1e-9),
        "fit_time_s": fit_time,
        "final": _clean(module.history[-1]) if module.history else None,
        "best": _clean(module.best_val()),
        "checkpoint_best": checkpoint.best_model_path or None,
        "checkpoint_last": str(last_path) if last_path.is_file() else None,
    }
    if cfg.run_test and not trainer.fast_dev_run:
        best = checkpoint.best_model_path or None
        trainer.test(module, datamodule=dm, ckpt_path=best, verbose=False, weights_only=False)
        out["test"] = _clean(module.last_test)
    return out


def _clean(d: dict | None) -> dict | None:
    if d is None:
        return None
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


# ----------------------------------------------------------------------------- evaluation


def evaluate_checkpoint(
    ckpt_path,
    *,
    trainer_cfg,
    split: str = "test",
    data=None,
    grid=None,
    data_updates=None,
    drop_cameras=(),
    extrinsic_noise_deg: float = 0.0,
    noise_seed: int = 0,
    quiet: bool = False,
    output_dir=None,
) -> dict | None:
    """Metrics of a checkpoint on a split (fractions, keys like "test/iou").

    The model and, unless `data` (a whole data config: another dataset) is given, the data come
    from the config stored in the checkpoint; `data_updates` (e.g. {"rig": "raised"}) changes
    keys of that data config. `drop_cameras` / `extrinsic_noise_deg` change the rig the model is
    shown (lara.training.perturb.PerturbedRig). `quiet` hides Lightning's progress bar and banners.
    Nothing is written (no logger, no checkpoints); `output_dir` is only Lightning's root dir.
    """
    from lara.training.perturb import PerturbedRig, kept_camera_indices

    if split not in ("val", "test"):
        raise ValueError(f"split must be val or test, got {split!r}")
    ckpt_path, ckpt = load_checkpoint(ckpt_path)  # read once: checked and used
    train_cfg = ckpt.get("lara_config")
    if not train_cfg:
        raise ValueError(f"ckpt_path: {ckpt_path} has no lara_config (not written by src/train.py)")
    run_cfg = OmegaConf.create(train_cfg)
    if grid is not None:
        run_cfg.grid = grid
    if data is not None:
        run_cfg.data = data  # replaces, not merges: another dataset has other keys
    if data_updates:
        unknown = [k for k in data_updates if k not in run_cfg.data]
        if unknown:
            raise ValueError(f"data keys {unknown} are not in the checkpoint's data config (keys: {sorted(run_cfg.data)})")
        run_cfg.data = OmegaConf.merge(run_cfg.data, dict(data_updates))
    run_cfg.data.grid = run_cfg.grid
    run_cfg.trainer = trainer_cfg

    L.seed_everything(int(run_cfg.seed), workers=True, verbose=not quiet)
    dm = build_datamodule(run_cfg)
    module = build_module(run_cfg, dm)
    missing, unexpected = module.load_state_dict(ckpt["state_dict"], strict=False)
    if missing or unexpected:
        raise ValueError(f"ckpt_path: {ckpt_path} does not match the model: missing {missing[:5]}, unexpected {unexpected[:5]}")
    drop, noise = list(drop_cameras), float(extrinsic_noise_deg)
    if drop or noise:
        cameras = dm.cameras
        kept = kept_camera_indices(cameras, drop, noise)  # bad arguments fail before any rendering
        dm.wrap_dataset = lambda ds: PerturbedRig(ds, cameras, drop=drop, noise_deg=noise, seed=noise_seed)
        if drop:
            module.model.num_cameras = len(kept)
    kwargs = trainer_kwargs(run_cfg)
    if quiet:
        kwargs.update(enable_progress_bar=False, enable_model_summary=False)
    trainer = L.Trainer(**kwargs, logger=False, default_root_dir=None if output_dir is None else str(output_dir))
    if split == "test":
        trainer.test(module, datamodule=dm, verbose=False)
        return module.last_test
    trainer.validate(module, datamodule=dm, verbose=False)
    return module.history[-1] if module.history else None


def evaluate(cfg: DictConfig) -> dict:
    """src/eval.py: evaluate a checkpoint on a split, write metrics.json in the eval output dir."""
    output_dir, _, overrides, _ = hydra_context()
    output_dir.mkdir(parents=True, exist_ok=True)
    drop, noise = list(cfg.eval.drop_cameras), float(cfg.eval.extrinsic_noise_deg)
    start = time.time()
    values = evaluate_checkpoint(
        cfg.ckpt_path,
        trainer_cfg=cfg.trainer,
        split=cfg.split,
        data=cfg.get("data"),
        grid=cfg.get("grid"),
        drop_cameras=drop,
        extrinsic_noise_deg=noise,
        noise_seed=cfg.eval.noise_seed,
        output_dir=output_dir,
    )
    ckpt_path = Path(str(cfg.ckpt_path)).expanduser()
    record = {
        "status": "ok",
        "checkpoint": str(ckpt_path),
        "split": cfg.split,
        "overrides": overrides,
        "drop_cameras": drop,
        "extrinsic_noise_deg": noise,
        cfg.split: _clean(values),
        "wall_time_s": time.time() - start,
        "output_dir": str(output_dir.resolve()),
    }
    write_json(output_dir / "metrics.json", record)
    print_summary({"status": "ok", cfg.split: values}, title=f"eval {ckpt_path.name} on {cfg.split}")
    return record


# ----------------------------------------------------------------------------- summary


def print_summary(record: dict, title: str = "run") -> None:
    """End-of-run table: status, IoUs, size and speed."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("status", str(record.get("status")))
    for section in ("best", "final", "test"):
        values = record.get(section) or {}
        for key, value in values.items():
            if "iou" in key or key in ("epoch", "step"):
                table.add_row(f"{section} {key}", f"{value:.4f}" if isinstance(value, float) else str(value))
    for key in ("num_params", "global_step", "train_samples_per_s", "wall_time_s"):
        value = record.get(key)
        table.add_row(key, f"{value:,.2f}" if isinstance(value, float) else f"{value:,}" if isinstance(value, int) else str(value))
    Console().print(table)
