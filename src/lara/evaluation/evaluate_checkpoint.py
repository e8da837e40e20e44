"""Evaluate a checkpoint written by src/train.py: on its own data, another dataset or a changed rig."""

from __future__ import annotations

import time
from pathlib import Path

import lightning as L
from omegaconf import DictConfig, OmegaConf

from lara.config_checks import ConfigError
from lara.eval_checks import check_eval_overrides, checkpoint_identity
from lara.evaluation.rig_changes import PerturbedRig, kept_camera_indices
from lara.training.build import build_datamodule, build_module, build_trainer
from lara.training.callbacks import BevExampleImages
from lara.training.checkpoints import load_checkpoint
from lara.training.malloc import apply_malloc
from lara.hydra_context import hydra_context
from lara.records import EvalRecord, upgraded_config
from lara.run_summary import print_summary


def checkpoint_config(ckpt_path, ckpt: dict, *, data=None, grid=None, data_updates=None) -> DictConfig:
    """The training config stored in a checkpoint, with the evaluation's data and grid changes.

    `data` (a whole data config: another dataset) replaces the stored one, `data_updates`
    (e.g. {"rig": "raised"}) changes keys of it, `grid` replaces the grid.
    """
    train_cfg = ckpt.get("lara_config")
    if not train_cfg:
        raise ConfigError(f"ckpt_path: {ckpt_path} has no lara_config (not written by src/train.py)")
    run_cfg = OmegaConf.create(upgraded_config(dict(train_cfg)))  # saved by an older version: today's keys
    if run_cfg.get("encoder_pretraining") is not None:
        # The checkpoint holds the trained encoder: the pretraining cache it started from is not needed.
        run_cfg.encoder_pretraining = None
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
    return run_cfg


def load_weights(module, ckpt: dict, ckpt_path) -> None:
    """Load a checkpoint's state_dict into a module rebuilt from its config; any mismatch is an error."""
    own = module.state_dict()
    wrong = [f"{k} {tuple(v.shape)} in the file, {tuple(own[k].shape)} in the model" for k, v in ckpt["state_dict"].items()
             if k in own and hasattr(v, "shape") and v.shape != own[k].shape]
    if wrong:  # the stored config does not describe these weights (edited, or written by another version)
        raise ConfigError(f"ckpt_path: {ckpt_path} does not match the model its own config builds: {len(wrong)} "
                          f"tensors differ in shape ({'; '.join(wrong[:3])})")
    missing, unexpected = module.load_state_dict(ckpt["state_dict"], strict=False)
    if missing or unexpected:
        raise ConfigError(f"ckpt_path: {ckpt_path} does not match the model: missing {missing[:5]}, unexpected {unexpected[:5]}")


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
    callbacks=(),
    checkpoint: dict | None = None,
) -> dict | None:
    """Metrics of a checkpoint on a split (fractions, keys like "test/iou").

    The model and, unless `data` (a whole data config: another dataset) is given, the data come
    from the config stored in the checkpoint; `data_updates` (e.g. {"rig": "raised"}) changes
    keys of that data config. `drop_cameras` / `extrinsic_noise_deg` change the rig the model is
    shown (lara.evaluation.rig_changes.PerturbedRig). `quiet` hides Lightning's progress bar and banners.
    Nothing is written (no logger, no checkpoints) but what `callbacks` write (eval.py: a PNG of a
    prediction); `output_dir` is Lightning's root dir, where such callbacks write.
    `checkpoint`: the file's content when the caller has already loaded it (it is read once).
    """
    if split not in ("val", "test"):
        raise ValueError(f"split must be val or test, got {split!r}")
    ckpt_path, ckpt = (Path(ckpt_path), checkpoint) if checkpoint is not None else load_checkpoint(ckpt_path)
    run_cfg = checkpoint_config(ckpt_path, ckpt, data=data, grid=grid, data_updates=data_updates)
    run_cfg.trainer = trainer_cfg

    L.seed_everything(int(run_cfg.seed), workers=True, verbose=not quiet)
    dm = build_datamodule(run_cfg)
    module = build_module(run_cfg, dm)  # for the rig it was trained on: the weights must fit
    load_weights(module, ckpt, ckpt_path)
    drop, noise = list(drop_cameras), float(extrinsic_noise_deg)
    if drop or noise:
        cameras = dm.cameras
        kept = kept_camera_indices(cameras, drop, noise)  # bad arguments fail before any rendering
        dm.wrap_datasets(lambda ds: PerturbedRig(ds, cameras, drop=drop, noise_deg=noise, seed=noise_seed))
        module.model.accept_num_cameras(len(kept))
    quiet_kwargs = {"enable_progress_bar": False, "enable_model_summary": False} if quiet else {}
    trainer = build_trainer(run_cfg, **quiet_kwargs, logger=False, callbacks=list(callbacks),
                            default_root_dir=None if output_dir is None else str(output_dir))
    if split == "test":
        trainer.test(module, datamodule=dm, verbose=False)
        return module.last_test
    trainer.validate(module, datamodule=dm, verbose=False)
    return module.history[-1] if module.history else None


def split_size(num_samples, split: str, data_cfg) -> tuple[dict, int | None]:
    """eval.num_samples as a change of the data config, and the number of samples the split then has.

    ({"num_test": N}, N) when given; ({}, the data config's own num_<split>, or None where the dataset
    fixes its splits, as nuScenes) when null.
    """
    key = f"num_{split}"
    own = data_cfg.get(key) if data_cfg is not None else None
    if num_samples is None:
        return {}, own if isinstance(own, int) else None
    if isinstance(num_samples, bool) or not isinstance(num_samples, int) or num_samples < 1:
        raise ConfigError(f"eval.num_samples={num_samples!r}: a positive whole number of samples, or null")
    if data_cfg is None or key not in data_cfg:
        target = data_cfg.get("_target_") if data_cfg is not None else None
        raise ConfigError(f"eval.num_samples={num_samples}: the data config ({target}) has no {key} key: "
                          f"its {split} split has a fixed size")
    return {key: num_samples}, num_samples


def evaluate(cfg: DictConfig) -> EvalRecord:
    """src/eval.py: evaluate a checkpoint on a split, write metrics.json in the eval output dir."""
    output_dir, _, overrides, _ = hydra_context()
    output_dir.mkdir(parents=True, exist_ok=True)
    drop, noise = list(cfg.eval.drop_cameras), float(cfg.eval.extrinsic_noise_deg)
    start = time.time()
    malloc = apply_malloc(cfg.malloc)  # before the datamodule forks its workers: they inherit it
    ckpt_path, ckpt = load_checkpoint(cfg.ckpt_path)
    stored = upgraded_config(dict(ckpt.get("lara_config") or {}))
    check_eval_overrides(cfg, stored)
    data = cfg.get("data")
    data_updates, num_samples = split_size(cfg.eval.get("num_samples"), cfg.split,
                                           data if data is not None else stored.get("data"))
    values = evaluate_checkpoint(
        ckpt_path,
        checkpoint=ckpt,
        trainer_cfg=cfg.trainer,
        split=cfg.split,
        data=data,
        grid=cfg.get("grid"),
        data_updates=data_updates,
        drop_cameras=drop,
        extrinsic_noise_deg=noise,
        noise_seed=cfg.eval.noise_seed,
        output_dir=output_dir,
        callbacks=[BevExampleImages()],  # the first sample's picture as a PNG in <output_dir>/bev_examples/
    )
    record = EvalRecord(
        checkpoint=str(ckpt_path),
        **checkpoint_identity(ckpt_path, ckpt),
        split=cfg.split,
        values=values,
        overrides=overrides,
        drop_cameras=drop,
        extrinsic_noise_deg=noise,
        num_samples=num_samples,
        wall_time_s=time.time() - start,
        output_dir=str(output_dir.resolve()),
        malloc=malloc,
    )
    record.write(output_dir / "metrics.json")
    print_summary({"status": "ok", cfg.split: values, "num_samples": num_samples, "wall_time_s": record.wall_time_s},
                  title=f"eval {ckpt_path.name} on {cfg.split}")
    return record
