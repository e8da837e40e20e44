"""src/train.py's run: check the config, decide about the run dir, fit, record, summarise.

A run never loses its outcome: metrics.json is written with status "running" once the config
is checked and the run dir decided, and "ok" or "failed" (with the error) at the end. In a
Hydra multirun a failed point returns normally so the sweep goes on; a single run re-raises.
"""

from __future__ import annotations

import logging
import time
import traceback

from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from lara.training import resume
from lara.training.context import hydra_context
from lara.training.fit import finish_wandb, fit
from lara.training.record import CHOICE_GROUPS, HPARAM_KEYS, RunRecord, result_config
from lara.training.summary import print_summary

log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> RunRecord:
    output_dir, choices, overrides, multirun = hydra_context()
    output_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = output_dir / "metrics.json"
    config = result_config(cfg)
    decision = resume.decide(resume.RunDirState.read(output_dir), config, multirun=multirun,
                             resume_finished=bool(cfg.resume_finished), resuming=bool(cfg.ckpt_path))
    resume.apply(decision, output_dir)
    if decision.action == "skip":
        return RunRecord.read(metrics_path)

    record = RunRecord(
        status="running",
        overrides=overrides,
        sweep_name=cfg.sweep_name,
        choices={k: choices.get(k) for k in CHOICE_GROUPS},
        hparams={k: OmegaConf.select(cfg, k, default=None) for k in HPARAM_KEYS},
        config=config,
        output_dir=str(output_dir.resolve()),
    )
    record.write(metrics_path)
    start = time.time()
    try:
        fit(cfg, output_dir, choices, record)
        record.status = "ok"
    except BaseException as e:  # noqa: BLE001 - recorded, then re-raised or returned
        record.status = "failed"
        record.error = f"{type(e).__name__}: {e}\n{traceback.format_exc()}"
        record.wall_time_s = time.time() - start
        record.write(metrics_path)
        log.error("run failed: %s (recorded in %s)", e, metrics_path)
        if multirun and isinstance(e, Exception):
            return record
        raise
    finally:
        finish_wandb()
    record.wall_time_s = time.time() - start
    record.write(metrics_path)
    if rank_zero_only.rank == 0:
        print_summary(record.to_dict(), title=f"{cfg.name}: {output_dir}")
    return record
