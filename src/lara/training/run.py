"""src/train.py's run: check the config, decide about the run dir, build, fit, record, summarise.

Nothing in the run dir is moved or rewritten before the config is checked and the model built:
a run that fails there leaves a finished run's files as they were. From then on a run never
loses its outcome: metrics.json is written with status "running", then "ok", "capped",
"interrupted" (SIGTERM, Ctrl-C, a cluster's requeue: last.ckpt holds the state to continue from)
or "failed" (with the error). In a Hydra multirun a failed point returns normally so the sweep
goes on; a single run re-raises, and an interrupted run always ends the process non-zero (a
sweep worker's process too, and a worker whose sweep process is gone stops its point as on SIGTERM).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path

import torch
from lightning.pytorch.utilities import rank_zero_only
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf

from lara.config_checks import validate_config
from lara.group_choices import check_choices_kept
from lara.paths import git_commit
from lara.model_keys import EMBEDDING_GROUPS, LARA_TARGET, check_model_keys, is_lara_key, model_target
from lara.training import resume, shared_runs
from lara.run_lock import RunDirBusy, hold_run_dir
from lara.training.checkpoints import SIGTERM_EXIT, check_checkpoint, sigterm_ends_the_run
from lara.hydra_context import hydra_context
from lara.training.build import encoder_weights_file
from lara.training.fit import build, finish_wandb, fit
from lara.training.malloc import apply_malloc
from lara.recipe import recipe_differences
from lara.records import CHOICE_GROUPS, HPARAM_KEYS, RunRecord, result_config, utc_iso
from lara.run_summary import print_summary

log = logging.getLogger(__name__)


def _checked(cfg: DictConfig) -> Path | None:
    """Check the config before anything is built or written; returns the checked ckpt_path, if any.

    The one place the config is checked for a run (src/train.py checks it before its imports too,
    so a bad value fails in a second; this call covers the Python API and sweep points).
    """
    check_choices_kept(cfg)
    check_model_keys(cfg)
    validate_config(cfg)
    if cfg.existing_run not in resume.EXISTING_RUN:
        raise ValueError(f"existing_run must be one of {list(resume.EXISTING_RUN)}, got {cfg.existing_run!r}")
    return check_checkpoint(cfg.ckpt_path) if cfg.ckpt_path and cfg.ckpt_path != "last" else None


def train(cfg: DictConfig) -> RunRecord:
    output_dir, choices, overrides, multirun = hydra_context()
    ckpt_path = _checked(cfg)
    # A process started by multiprocessing: a worker of Hydra's joblib launcher (loky), a spawned
    # DDP rank. None in a process of its own (a plain run, a submitit job, a subprocess DDP rank).
    parent = getattr(multiprocessing.parent_process(), "pid", None)
    try:
        if parent is not None and os.getppid() != parent:  # re-parented: the sweep that handed it this point is gone
            raise SystemExit(f"{output_dir}: not started, its sweep's process is gone (this worker outlived it); "
                             "re-run the sweep command to continue the sweep")
        # One writer per run dir, for the run's whole life (DDP ranks > 0 share rank 0's dir); SIGTERM
        # before or between Lightning's stages ends the run as one inside them does (interrupted, 143).
        with hold_run_dir(output_dir, enabled=rank_zero_only.rank == 0), sigterm_ends_the_run(), \
                _stopped_when_gone(parent):
            return _train(cfg, output_dir, choices, overrides, multirun, ckpt_path)
    except RunDirBusy as e:
        # Said now: in a multirun, Hydra's basic launcher keeps a point's exception and goes on to the
        # next point, raising it only when the whole sweep has ended (a single run's is printed by Hydra).
        if multirun:
            log.error("%s", e)
        raise
    except SystemExit as e:
        if parent is None:
            raise
        # loky catches a task's SystemExit and gives the worker the next point, so an interrupted
        # sweep (SIGTERM to its processes: scancel, timeout, kill) would go on training points
        # without its parent: the worker ends here instead, with the run's exit code.
        if not isinstance(e.code, int):
            log.error("%s", e.code)
        logging.shutdown()
        sys.stdout.flush(), sys.stderr.flush()
        os._exit(e.code if isinstance(e.code, int) and e.code else 1)


@contextmanager
def _stopped_when_gone(parent: int | None, every_s: float = 1.0):
    """While the block runs, SIGTERM this process once `parent` is gone (the sweep's own process was
    killed alone): the point then ends as on SIGTERM, recorded interrupted with a checkpoint to
    continue from, instead of training on, orphaned, beside the re-run that the user starts next."""
    if parent is None:
        yield
        return
    done = threading.Event()

    def watch() -> None:
        while not done.wait(every_s):
            if os.getppid() != parent:
                log.warning("the sweep's process (pid %d) is gone: stopping this point as on SIGTERM", parent)
                os.kill(os.getpid(), signal.SIGTERM)
                return

    watcher = threading.Thread(target=watch, name="lara-parent-watch", daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()


def _train(cfg: DictConfig, output_dir: Path, choices: dict, overrides: list, multirun: bool,
           ckpt_path: Path | None) -> RunRecord:
    metrics_path = output_dir / "metrics.json"
    lara = model_target(cfg) == LARA_TARGET  # a baseline's record leaves out LaRa's settings (lara.model_keys)
    config = result_config(cfg)
    state = resume.RunDirState.read(output_dir)
    choices_kept = {k: choices.get(k) for k in CHOICE_GROUPS if not (k in EMBEDDING_GROUPS and not lara)}
    if multirun and cfg.resume_finished and state.record is None and not state.files and not state.record_error:
        shared = _shared_run(cfg, config, output_dir, overrides, choices_kept)
        if shared is not None:
            return shared
    decision = resume.decide(state, config, multirun=multirun, resume_finished=bool(cfg.resume_finished),
                             existing_run=cfg.existing_run, ckpt_path=cfg.ckpt_path, run_dir=output_dir)
    if decision.action == "skip":
        resume.apply(decision, state, output_dir)
        return RunRecord.read(metrics_path)
    if decision.action == "refuse":
        resume.apply(decision, state, output_dir)  # raises ExistingRunError with the options
    if decision.resume_from:
        ckpt_path = check_checkpoint(decision.resume_from)
    earlier_s = resume.earlier_wall_time_s(state, ckpt_path)
    own_last = resume.continues_own_last(state, ckpt_path)

    record = RunRecord(
        status="running",
        overrides=overrides,
        sweep_name=cfg.sweep_name,
        commit=git_commit(),
        choices=choices_kept,
        hparams={k: OmegaConf.select(cfg, k, default=None) for k in HPARAM_KEYS if lara or not is_lara_key(k)},
        config=config,
        recipe_differences=recipe_differences(cfg, choices.get("experiment")),  # None: no experiment
        output_dir=str(output_dir.resolve()),
        continued_from=None if ckpt_path is None else {
            "checkpoint": str(ckpt_path),
            "step": state.last.step if own_last else None,
            "earlier_wall_time_s": earlier_s},
    )
    if own_last:  # until this attempt writes a checkpoint, the one it continues is the state to continue from
        record.global_step, record.epochs = state.last.step, state.last.epoch
        record.checkpoint_last, record.wall_time_s = str(state.last.path), earlier_s
    # wall_time_s counts the earlier attempts this run continues, so a sweep page gives what a point
    # cost, not its last attempt; fit_time_s stays this attempt's.
    start = time.time() - (earlier_s or 0.0)
    record.started_at = utc_iso(time.time())
    try:
        record.malloc = apply_malloc(cfg.malloc)  # before any worker forks: they inherit it
        dm, module = build(cfg, choices)
        record.encoder_weights = encoder_weights_file(cfg)  # the file build read, so it is there to hash
    except BaseException as e:  # noqa: BLE001 - a finished run (or an unreadable record) is left as it was
        return _failed(record, e, start, metrics_path, multirun, write=not (state.finished or state.record_error))
    output_dir.mkdir(parents=True, exist_ok=True)
    record.previous_run = resume.apply(decision, state, output_dir)
    record.write(metrics_path)

    def checkpointed(trainer, path: str) -> None:
        """A SIGKILL loses at most the time since this: the record names the checkpoint a re-run continues."""
        record.global_step, record.epochs = int(trainer.global_step), int(trainer.current_epoch)
        record.checkpoint_last = path
        # read while training: a DDP launcher without OMP_NUM_THREADS sets the count when fit starts
        record.torch_threads = torch.get_num_threads()
        record.wall_time_s = time.time() - start
        record.write(metrics_path)

    try:
        fit(cfg, output_dir, choices, record, dm, module, ckpt_path=ckpt_path, on_write=checkpointed,
            expected_step=state.last.step if own_last else None)
        record.status = "capped" if record.stopped_by else "ok"
    except BaseException as e:  # noqa: BLE001 - recorded, then re-raised or returned
        return _failed(record, e, start, metrics_path, multirun, write=True)
    finally:
        finish_wandb()
    record.wall_time_s, record.ended_at = time.time() - start, utc_iso(time.time())
    record.torch_threads = torch.get_num_threads()
    record.write(metrics_path)
    if rank_zero_only.rank == 0:
        print_summary(record.to_dict(), title=f"{cfg.name}: {output_dir}")
        if record.status == "capped":
            log.warning(capped_note(record, cfg))
    return record


def _shared_run(cfg: DictConfig, config: dict, output_dir: Path, overrides: list, choices: dict) -> RunRecord | None:
    """The finished run of this point's exact result config in one of `reuse_runs_from`, copied into
    this point's empty dir (global rank zero copies; every rank returns the record); None: none found."""
    dirs = list(OmegaConf.select(cfg, "reuse_runs_from", default=None) or [])
    found = shared_runs.find_same_run(dirs, config, exclude=output_dir) if dirs else None
    if found is None:
        return None
    source, record = found
    if rank_zero_only.rank == 0:
        record = shared_runs.copy_run(source, record, output_dir, overrides=overrides, sweep_name=cfg.sweep_name,
                                      choices=choices)
    log.info("%s: not trained; the same run (same result config, status ok) is %s, copied here with its curves%s "
             "(reuse_runs_from; its W&B run, if any, is in that sweep's group)", output_dir, source,
             " and checkpoints" if (source / "checkpoints").is_dir() else "")
    return record


def capped_note(record: RunRecord, cfg: DictConfig) -> str:
    """The plain-words line under the summary of a run that max_minutes stopped."""
    planned = OmegaConf.select(cfg, "trainer.max_steps", default=None)
    of = f" of {planned:,}" if isinstance(planned, int) and planned > 0 else ""
    return (f"this run did NOT train its full schedule: max_minutes={cfg.max_minutes} stopped it at step "
            f"{record.global_step:,}{of}. Its metrics.json says status capped, and sweep reports leave it out of "
            "their means unless asked (src/report.py --include-capped). Set max_minutes=null to train the full schedule.")


def _exit_code(e: BaseException) -> int:
    """SIGTERM (Lightning's SIGTERMException, with or without its code): 143, as a shell reports a
    SIGTERM death; Ctrl-C: 130; any other exit: its own non-zero code, else 1."""
    if isinstance(e, SIGTERMException):
        return SIGTERM_EXIT
    if isinstance(e, KeyboardInterrupt):
        return 130
    code = getattr(e, "code", None)
    return code if isinstance(code, int) and code != 0 else 1


def _failed(record: RunRecord, e: BaseException, start: float, metrics_path: Path, multirun: bool,
            write: bool) -> RunRecord:
    """Record a failure (when `write`); a sweep point returns it so the sweep goes on, a single run re-raises.

    SIGTERM (Lightning's SIGTERMException), Ctrl-C and a cluster's requeue (SystemExit) are recorded
    as interrupted and always end the process, with a non-zero exit code.
    """
    interrupted = isinstance(e, (SystemExit, KeyboardInterrupt))
    record.status = "interrupted" if interrupted else "failed"
    record.error = f"{type(e).__name__}: {e}\n{traceback.format_exc()}"
    if not (interrupted and record.checkpoint_last):
        # an interrupted run that wrote a checkpoint keeps that checkpoint's step, epoch and wall time:
        # what a re-run continues from (the work after it is done again)
        record.wall_time_s = time.time() - start
    record.ended_at = utc_iso(time.time())
    if write:
        metrics_path.parent.mkdir(parents=True, exist_ok=True)
        record.write(metrics_path)
        log.error("run %s: %s (recorded in %s)", record.status, repr(e), metrics_path)
    if interrupted:
        code = _exit_code(e)
        if write and rank_zero_only.rank == 0:
            where = (f"re-running the command continues from {record.checkpoint_last} (step {record.global_step})"
                     if record.checkpoint_last else "no checkpoint was written: re-running the command starts again")
            log.warning("%s: exit %d; %s", type(e).__name__, code, where)
        raise SystemExit(code) from e
    if multirun and isinstance(e, Exception):
        return record
    raise e
