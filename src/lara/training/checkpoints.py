"""Checkpoint files: the callbacks that write them during fit, and the one way to open one.

Every checkpoint is opened with torch.load(weights_only=True): tensors and plain containers
only, so a crafted file cannot run code when it is opened. What the project writes needs no
allow-list: Lightning's state (loops, callbacks, optimiser and scheduler state dicts) and the
module's own keys (lara_config as a plain dict from OmegaConf.to_container, lara_choices,
lara_history) are all plain types (tests/test_checkpoints.py).
"""

from __future__ import annotations

import logging
import os
import pickle
import random
import re
import signal
import threading
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.utilities.exceptions import SIGTERMException

from lara.config_checks import ConfigError
from lara.training.module import BEST_MONITOR

log = logging.getLogger(__name__)

# What a process stopped by SIGTERM exits with (128 + 15, as a shell reports a SIGTERM death):
# schedulers and wrappers that requeue on it see a preempted job, not a failed one.
SIGTERM_EXIT = 143
# A written checkpoint: (trainer, its path) -> None. fit() records the step, epoch and wall time
# of every last.ckpt in metrics.json, so an interrupted record says what a re-run continues from.
OnWrite = Callable[[L.Trainer, str], None]


class LatestCheckpoint(ModelCheckpoint):
    """last.ckpt, rewritten at every validation, telling `on_write` each time it is written."""

    def __init__(self, ckpt_dir: Path, on_write: OnWrite | None = None):
        super().__init__(dirpath=str(ckpt_dir), filename="last", enable_version_counter=False)
        self.on_write = on_write

    def _save_checkpoint(self, trainer, filepath: str) -> None:
        super()._save_checkpoint(trainer, filepath)
        if self.on_write is not None:
            self.on_write(trainer, filepath)


def checkpoint_callbacks(ckpt_dir: Path, on_write: OnWrite | None = None) -> tuple[ModelCheckpoint, ModelCheckpoint]:
    """best-epoch{E}-step{S}.ckpt (best val/iou) and last.ckpt (rewritten at every validation).

    The best file's name has no "=" (Lightning's default `epoch=5`), so it can be given to a
    command as it is: Hydra's override parser reads `ckpt_path=.../best-epoch=5-step=3000.ckpt`
    as a second "=" (such older names work quoted: 'ckpt_path="<file>"').
    Lightning's save_last=True rewrites last.ckpt only when a new best is saved, so after the
    best validation it would lag behind the run; a second callback without a monitor keeps it
    current. fit() also saves it once more when fit ends.
    """
    best = ModelCheckpoint(dirpath=str(ckpt_dir), filename="best-epoch{epoch}-step{step}", monitor=BEST_MONITOR,
                           mode="max", auto_insert_metric_name=False)
    return best, LatestCheckpoint(ckpt_dir, on_write)


def load_checkpoint(path) -> tuple[Path, dict]:
    """(path, loaded checkpoint); a missing or unreadable checkpoint is named before any work starts."""
    p = Path(str(path)).expanduser()
    if not p.is_file():
        raise ConfigError(f"ckpt_path: no checkpoint file at {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL (\S+)", str(e))
        if not found:  # not a pickle at all (a text file, a truncated file); torch's advice to load it
            # with weights_only=False is not repeated: that is what must not be done with such a file
            reason = str(e).split("WeightsUnpickler error:")[-1].strip().splitlines()[0]
            raise ConfigError(f"ckpt_path: {p} is not a readable checkpoint ({reason})") from None
        raise ConfigError(
            f"ckpt_path: {p} holds a Python object ({found.group(1)}) that is not a tensor or a plain container; it "
            "was refused without running it (loading such an object can run any code). Checkpoints written by "
            "src/train.py hold none: this file was written by something else."
        ) from None
    except Exception as e:  # corrupt, truncated or not a torch file
        raise ConfigError(f"ckpt_path: {p} is not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ConfigError(f"ckpt_path: {p} is not a Lightning checkpoint (no state_dict)")
    return p, ckpt


def check_checkpoint(path) -> Path:
    """The checkpoint's path, once it has been opened and found to be a Lightning checkpoint."""
    return load_checkpoint(path)[0]


class ResumeState(L.Callback):
    """What a continued run needs besides Lightning's own state, and one Lightning fix.

    - The random number generators (torch, CUDA, numpy, Python) are saved with every checkpoint
      and restored before fit, so a run continued from an epoch-end checkpoint draws the same
      random numbers in training (drop path) as the uninterrupted run. The data order does not
      depend on them (lara.data.datamodule.EpochShuffle).
    - Lightning 2.6 counts the epoch of an epoch-end checkpoint twice when it restores it with
      max_steps set (FitLoop.restarting is forced on for "iteration-based training", the restart
      stage is RESTARTED_ON_EPOCH_END and FitLoop.on_advance_end runs once more for the restored
      epoch, incrementing epoch_progress.processed a second time): max_epochs is then reached one
      epoch early. Taking that increment back before the loop runs makes the continued run stop
      where the uninterrupted one does (tests/test_resume.py, both stopping rules). The same replay
      of the epoch's end runs TrainingEpochLoop.on_advance_end once more, incrementing
      `_batches_that_stepped` (the loggers' step) a second time; that is taken back too.
    """

    def __init__(self, expected_step: int | None = None):
        # the step of the last.ckpt that resume.decide() chose to continue from: the loaded file must
        # be that one (a file rewritten between the decision and the load is refused, not trained on)
        self.expected_step = expected_step
        self.start_step: int | None = None  # the step this attempt's training started from (None: it trained nothing)

    def state_dict(self) -> dict:
        np_state = np.random.get_state()
        state = {
            "torch": torch.get_rng_state(),
            "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                      "has_gauss": int(np_state[3]), "gauss": float(np_state[4])},
            "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict) -> None:
        torch.set_rng_state(state["torch"])
        n = state["numpy"]
        np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
        version, internal, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))
        if "cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda"])

    def on_train_start(self, trainer, pl_module) -> None:
        loop = trainer.fit_loop
        if loop.restarted_on_epoch_end:
            loop.epoch_progress.total.processed -= 1
            loop.epoch_progress.current.processed -= 1
            loop.epoch_loop._batches_that_stepped -= 1
        if trainer.ckpt_path and self.expected_step is not None and trainer.global_step != self.expected_step:
            raise ConfigError(
                f"{trainer.ckpt_path} changed after this run chose to continue from it: it held step "
                f"{self.expected_step}, it now holds step {trainer.global_step}. Another process wrote it; "
                "nothing was trained. Run the command again once that process has ended.")
        self.start_step = int(trainer.global_step)
        if trainer.ckpt_path:
            log.warning("continuing from step %d (epoch %d) of %s", trainer.global_step, trainer.current_epoch,
                        trainer.ckpt_path)


class CheckpointOnSigterm(L.Callback):
    """SIGTERM, and the signal a submitit job gets before its time limit, end fit after the current
    batch with a checkpoint.

    SIGTERM (scancel, a cluster's preemption, kill): Lightning's handler only sets
    trainer.received_sigterm and stops at the epoch's end, which can be long after the cluster's
    kill. Here last.ckpt is rewritten with the state after that batch; train() records status
    interrupted and exits non-zero.

    In a submitit job (launcher=slurm): sbatch's `--signal=USR2@<signal_delay_s>` sends USR2 that
    long before the time limit (and at a preemption where the cluster sets
    PreemptParameters=send_user_signal). submitit's handler for it requeues the job and exits at
    once, in the middle of a step, without a checkpoint. During fit that handler is held back: the
    signal is noted, last.ckpt is written after the batch, and then submitit's handler runs (rank 0:
    `scontrol requeue`, then exit; the requeued job continues from last.ckpt through resume.decide).

    Under DDP the ranks decide together (any rank signalled: all save, at the same batch), since
    saving a checkpoint waits for every rank.
    """

    def __init__(self, last_path: Path, on_write: OnWrite | None = None):
        self.last_path = Path(last_path)
        self.on_write = on_write
        self._signum = None  # submitit's requeue signal, in a submitit job
        self._submitit_handler = None
        self._held_frame = None  # the frame submitit's handler gets once last.ckpt is written

    def on_train_start(self, trainer, pl_module) -> None:
        # after the Trainer has set its own handlers: it puts back the ones it found when fit ends
        if "SUBMITIT_FOLDER" not in os.environ:  # set by submitit in its jobs
            return
        from submitit.core.job_environment import JobEnvironment

        self._signum = JobEnvironment._usr_sig()  # USR2, or $SUBMITIT_PREEMPT_SIGNAL
        handler = signal.getsignal(self._signum)
        if callable(handler):
            self._submitit_handler = handler
            signal.signal(self._signum, self._hold)

    def _hold(self, signum, frame) -> None:
        self._held_frame = frame

    def _release(self) -> None:
        """Give the signal back to submitit's handler."""
        if self._submitit_handler is not None:
            signal.signal(self._signum, self._submitit_handler)
            self._submitit_handler = None

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        signalled = trainer.received_sigterm or self._held_frame is not None
        if not trainer.strategy.reduce_boolean_decision(signalled, all=False):
            return
        trainer.save_checkpoint(self.last_path)
        if self.on_write is not None:
            self.on_write(trainer, str(self.last_path))
        name = "SIGTERM" if self._held_frame is None else signal.Signals(self._signum).name
        log.warning("%s: saved %s at step %d; stopping", name, self.last_path, trainer.global_step)
        if self._held_frame is not None:
            handler, frame = self._submitit_handler, self._held_frame
            self._held_frame = None
            self._release()
            try:
                handler(self._signum, frame)  # rank 0: requeue and sys.exit(-1); other ranks return
            except Exception as e:  # noqa: BLE001 - not requeued (timed out too often, scontrol failed)
                log.warning("submitit did not requeue the job: %s", e)
        raise SIGTERMException(SIGTERM_EXIT)

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._release()

    def teardown(self, trainer, pl_module, stage: str) -> None:
        held = self._held_frame is not None
        self._held_frame = None
        self._release()
        if held:  # it came after the last batch (final validation): submitit requeues now
            signal.raise_signal(self._signum)


@contextmanager
def sigterm_ends_the_run():
    """While the block runs, SIGTERM outside a Lightning stage (building the model, between fit and
    test) ends the run at once with SIGTERMException(143), which train() records as interrupted.

    Inside a stage Lightning composes its own handler with this one (it keeps a handler it finds):
    there this one does nothing, and Lightning's flag stops the stage at the next batch
    (CheckpointOnSigterm). A handler someone else set (submitit's, which ignores SIGTERM in its
    jobs) is left in place, and so is everything off the main thread (signals go to it only).
    """
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        yield
        return

    def handler(signum, frame) -> None:
        if signal.getsignal(signal.SIGTERM) is handler:  # not inside a Lightning stage's composed handler
            raise SIGTERMException(SIGTERM_EXIT)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


class KeepCsvRows(L.Callback):
    """A continued run keeps the rows its run dir's metrics.csv had before the checkpoint's step.

    Lightning's CSV writer deletes metrics.csv when it starts in a dir that is not empty; the
    rows read before fit are given back to it, those at or after the continued step dropped
    (the continued run logs them again), so the file holds one row per logged step.
    """

    def __init__(self, rows: list[dict]):
        self.rows = rows

    def on_train_start(self, trainer, pl_module) -> None:
        from lightning.pytorch.loggers import CSVLogger

        kept = [r for r in self.rows if r.get("step") not in (None, "") and int(float(r["step"])) < trainer.global_step]
        for logger in trainer.loggers:
            if isinstance(logger, CSVLogger):
                logger.experiment.metrics[:0] = kept  # written with the next rows, under one header


def csv_rows(path: Path) -> list[dict]:
    """The rows of a metrics.csv (none when there is no file)."""
    import csv

    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
