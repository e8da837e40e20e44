"""One training run: build, fit, validate the end state, test the best (or the last) checkpoint."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import Timer
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf

from lara.data.datamodule import BevDataModule
from lara.training.build import build_datamodule, build_logger, build_module, build_trainer
from lara.training.callbacks import logging_callbacks
from lara.training.checkpoints import (SIGTERM_EXIT, CheckpointOnSigterm, KeepCsvRows, OnWrite, ResumeState,
                                       checkpoint_callbacks, csv_rows)
from lara.training.module import BevSegmentationModule
from lara.records import RunRecord, clean_metrics
from lara.training.total_batch import log_total_batch

log = logging.getLogger(__name__)


def build(cfg: DictConfig, choices: dict) -> tuple[BevDataModule, BevSegmentationModule]:
    """The datamodule and the LightningModule of a config (seeded); nothing is rendered or written."""
    L.seed_everything(int(cfg.seed), workers=True)
    torch.set_float32_matmul_precision(cfg.matmul_precision)
    dm = build_datamodule(cfg)
    module = build_module(cfg, dm)
    module.run_config = OmegaConf.to_container(cfg, resolve=True)  # plain containers: weights_only loads it
    module.run_choices = choices
    return dm, module


def fit(cfg: DictConfig, output_dir: Path, choices: dict, record: RunRecord, dm: BevDataModule,
        module: BevSegmentationModule, ckpt_path: Path | None = None, *, on_write: OnWrite | None = None,
        expected_step: int | None = None) -> None:
    """Train `module` as `cfg` says into output_dir/checkpoints (resuming from `ckpt_path`, which must
    hold `expected_step` when given); fills in `record` (steps, speed, metrics, checkpoints).
    `on_write(trainer, path)` is told of every last.ckpt written."""
    if cfg.fail_for_test:
        raise RuntimeError("fail_for_test")
    record.num_params = sum(p.numel() for p in module.model.parameters())

    ckpt_dir = output_dir / "checkpoints"
    last_path = ckpt_dir / "last.ckpt"
    checkpoint, latest = checkpoint_callbacks(ckpt_dir, on_write)
    resume_state = ResumeState(expected_step)
    callbacks = [checkpoint, latest, resume_state, CheckpointOnSigterm(last_path, on_write),
                 *logging_callbacks(cfg)]
    if ckpt_path is not None:  # read before the CSV logger starts (it deletes the file)
        callbacks.append(KeepCsvRows(csv_rows(output_dir / "metrics.csv")))
    logger = build_logger(cfg, output_dir, choices)
    budget = {"max_time": {"minutes": float(cfg.max_minutes)}} if cfg.max_minutes else {}
    trainer = build_trainer(cfg, **budget, logger=logger, callbacks=callbacks, default_root_dir=str(output_dir))
    record.total_batch, record.batchnorm_samples = log_total_batch(trainer, dm.batch_size, bool(cfg.trainer.get("sync_batchnorm")), log)

    fit_start = time.time()
    trainer.fit(module, datamodule=dm, ckpt_path=str(ckpt_path) if ckpt_path else None, weights_only=True)
    fit_time = time.time() - fit_start
    if _stopped_by_the_clock(trainer):
        record.stopped_by = "max_minutes"
    if not trainer.fast_dev_run:
        trainer.save_checkpoint(last_path)  # the end state, also when max_minutes stopped fit mid-epoch
        if on_write is not None:
            on_write(trainer, str(last_path))
    _stop_if_signalled(trainer, last_path)
    # A time budget can stop mid-epoch: validate the final weights so "final" is the end state.
    if not trainer.fast_dev_run and (not module.history or module.history[-1]["step"] != trainer.global_step):
        trainer.validate(module, datamodule=dm, verbose=False)
        _stop_if_signalled(trainer, last_path)

    record.global_step = int(trainer.global_step)
    record.epochs = int(trainer.current_epoch)
    # This attempt's speed: the steps it trained (not those of the run it continued) over its fit time.
    trained = None if resume_state.start_step is None else trainer.global_step - resume_state.start_step
    record.train_samples_per_s = None if not trained else trained * record.total_batch / max(fit_time, 1e-9)
    record.fit_time_s = fit_time
    record.final = clean_metrics(module.history[-1]) if module.history else None
    record.best = clean_metrics(module.best_val())
    record.checkpoint_best = checkpoint.best_model_path or None
    record.checkpoint_last = str(last_path) if last_path.is_file() else None
    if cfg.run_test and not trainer.fast_dev_run:
        tested = record.checkpoint_last if cfg.test_checkpoint == "last" else record.checkpoint_best
        if tested:
            # The file's state_dict, loaded here rather than by test(ckpt_path=...): there a weight-averaging
            # callback would load the raw weights it keeps beside the averaged ones (current_model_state),
            # and an EMA run would test weights other than those it validated and saved.
            module.load_state_dict(torch.load(tested, map_location="cpu", weights_only=True)["state_dict"])
        trainer.test(module, datamodule=dm, verbose=False)
        _stop_if_signalled(trainer, last_path)
        record.test = clean_metrics(module.last_test)
        record.checkpoint_tested = tested


def _stop_if_signalled(trainer: L.Trainer, last_path: Path) -> None:
    """SIGTERM during a stage's last batch ends the stage normally with Lightning's flag set (its loops
    raise only between batches): stop here, last.ckpt (the end state) is what a re-run continues."""
    if trainer.received_sigterm:
        log.warning("SIGTERM: %s holds the end state (step %d); stopping", last_path, trainer.global_step)
        raise SIGTERMException(SIGTERM_EXIT)


def _stopped_by_the_clock(trainer: L.Trainer) -> bool:
    """True when Lightning's Timer (trainer max_time, from max_minutes) ended fit before its schedule did."""
    timer = next((c for c in trainer.callbacks if isinstance(c, Timer)), None)
    remaining = None if timer is None else timer.time_remaining()
    if remaining is None or remaining > 0:
        return False
    if trainer.max_steps > 0:
        return trainer.global_step < trainer.max_steps
    return trainer.max_epochs is not None and trainer.current_epoch < trainer.max_epochs


def finish_wandb() -> None:
    """Close the W&B run of this process, if any (a failed run must not leave it open)."""
    try:
        import wandb

        if wandb.run is not None:
            wandb.finish()
    except Exception:  # noqa: BLE001 - wandb missing or already closed
        pass
