"""What a run does with the run dir it is given: the previous run found there, and why.

`decide()` is a pure function of the dir's state (`RunDirState.read`) and the config; `apply()`
carries the decision out, after train() has checked the config and built the model, so a run
that fails its checks has moved or rewritten nothing.

An interrupted run (status running: killed, e.g. SIGKILL or a node failure; or interrupted:
SIGTERM, Ctrl-C, a cluster's requeue) with a checkpoints/last.ckpt continues from it when its
command is run again: a single run given its dir (hydra.run.dir=...) and a sweep point alike,
unless existing_run=rerun / overwrite (or resume_finished=false for a sweep) asks for a fresh
start. It continues only from a readable last.ckpt written with the same result config;
otherwise the run is refused, naming the file and the keys that differ. `ckpt_path=last`
continues the dir's last.ckpt whatever the dir's status, or fails naming where it looked.

A single run into a dir that holds a finished run (status ok or capped) does what
`existing_run` says: refuse (the default), continue (resume it from its last.ckpt), rerun
(train again; the old files are kept as generation N: checkpoints.previous-N/,
metrics.previous-N.json, wandb.previous-N/, ...) or overwrite (delete them). A sweep point
(multirun) follows `resume_finished`: a finished point with the same result config is skipped,
any other runs again with the old files kept the same way. Nothing is deleted but by
existing_run=overwrite.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from hydra.errors import CompactHydraException
from lightning.pytorch.utilities import rank_zero_only

from lara.training.checkpoints import load_checkpoint
from lara.records import RunRecord, config_changes, flat_config

log = logging.getLogger(__name__)

EXISTING_RUN = ("refuse", "continue", "rerun", "overwrite")
# What a run leaves in its dir, other than .hydra/ and train.log (which Hydra owns and appends to).
# wandb/ (offline runs) and wandb_run_id go with the checkpoints, so `wandb sync <dir>/wandb/offline-run-*`
# never uploads a set-aside attempt.
RUN_FILES = ("checkpoints", "metrics.json", "metrics.csv", "hparams.yaml", "wandb", "wandb_run_id")
# Statuses of a run that stopped before its end and may continue from its last.ckpt.
INTERRUPTED = ("running", "interrupted")
# Keys a continued run may change on purpose (existing_run=continue, ckpt_path=last: train longer).
SCHEDULE_KEYS = ("trainer.max_steps", "trainer.max_epochs")
# Keys that are not part of the result config compared before continuing.
NOT_COMPARED = ("ckpt_path",)


class ExistingRunError(RuntimeError, CompactHydraException):
    """The run dir holds a run and the config does not say what to do with it (Hydra prints the
    message without a traceback)."""


@dataclass(frozen=True)
class LastCheckpoint:
    """The run dir's checkpoints/last.ckpt: its step and flat config, or why it cannot be read."""

    path: Path
    step: int | None = None
    config: dict | None = None  # flat_config() of the checkpoint's lara_config
    error: str | None = None  # unreadable (truncated, not a checkpoint): the reason
    epoch: int | None = None

    @classmethod
    def read(cls, path: Path) -> LastCheckpoint:
        try:
            _, ckpt = load_checkpoint(path)
        except ValueError as e:
            return cls(path, error=str(e))
        config = ckpt.get("lara_config")
        return cls(path, int(ckpt.get("global_step", 0)), flat_config(config) if isinstance(config, dict) else None,
                   epoch=int(ckpt.get("epoch", 0)))


@dataclass(frozen=True)
class RunDirState:
    """What a run dir holds before the run starts."""

    record: RunRecord | None  # its metrics.json, if readable
    files: tuple[str, ...]  # the RUN_FILES present (checkpoints/ only when not empty)
    last: LastCheckpoint | None = None  # checkpoints/last.ckpt, when there is one
    record_error: str | None = None  # metrics.json is there but cannot be read: why (the run is refused)

    @classmethod
    def read(cls, output_dir: Path) -> RunDirState:
        present = []
        for name in RUN_FILES:
            p = output_dir / name
            if p.is_file() or (p.is_dir() and any(p.iterdir())):
                present.append(name)
        last = output_dir / "checkpoints" / "last.ckpt"
        record, record_error = None, None
        if (output_dir / "metrics.json").exists():
            try:
                record = RunRecord.read(output_dir / "metrics.json")
            except (OSError, ValueError) as e:  # damaged, truncated, not a record: never taken for "no run"
                record_error = str(e) if str(output_dir) in str(e) else f"{output_dir / 'metrics.json'}: {e}"
        return cls(record, tuple(present), LastCheckpoint.read(last) if last.is_file() else None, record_error)

    @property
    def interrupted(self) -> bool:
        """Stopped before its end, with a last.ckpt to continue from."""
        return self.record is not None and self.record.status in INTERRUPTED and self.last is not None

    @property
    def finished(self) -> bool:
        return self.record is not None and self.record.finished


@dataclass(frozen=True)
class Decision:
    action: str  # run | skip (return the finished record) | refuse (raise ExistingRunError(reason))
    reason: str  # one line for the log, or the refusal
    previous: str = "leave"  # the previous run's files: leave | keep (as a numbered generation) | delete
    resume_from: str | None = None  # a checkpoint to continue from
    warn: bool = False  # the reason deserves a warning, not an info line


def decide(state: RunDirState, current_config: dict, *, multirun: bool, resume_finished: bool,
           existing_run: str, ckpt_path: str | None, run_dir: Path) -> Decision:
    """What to do with the previous run in `run_dir` (`ckpt_path`: the user resumes from that file,
    or "last": from the dir's checkpoints/last.ckpt)."""
    prev = state.record
    if state.record_error and ckpt_path != "last":
        return _damaged_record(state, current_config, multirun=multirun, existing_run=existing_run)
    if ckpt_path == "last":
        if state.last is None:
            return Decision("refuse", f"ckpt_path=last: there is no {run_dir / 'checkpoints' / 'last.ckpt'} to "
                                      "continue from; give the run's dir (hydra.run.dir=<run dir>) or a file (ckpt_path=<file>)")
        return _continue(state, current_config, "ckpt_path=last", schedule_may_change=True)
    keep = "keep" if state.files and not ckpt_path else "leave"  # resuming keeps the dir as it is
    fresh = "new run" if prev is None else f"previous run was {prev.status}"
    if multirun:
        if resume_finished and prev is not None and prev.status == "ok":
            if prev.config is None:  # written before metrics.json recorded the config
                return Decision("skip", "it already finished, but its config was not recorded so it cannot be "
                                        "checked against this one; resume_finished=false reruns it", warn=True)
            changes = config_changes(prev.config, current_config)
            if not changes:
                return Decision("skip", "it already finished (status ok); resume_finished=false reruns it")
            more = f"; and {len(changes) - 5} more" if len(changes) > 5 else ""
            return Decision("run", f"its finished result was made with another config ({'; '.join(changes[:5])}"
                                   f"{more}); its files are kept", previous=keep, warn=True)
        if resume_finished and state.interrupted and not ckpt_path:
            return _continue(state, current_config, f"it was {prev.status} (resume_finished=false starts it again)")
        return Decision("run", fresh, previous=keep)
    if state.interrupted and not ckpt_path:
        if existing_run in ("refuse", "continue"):
            return _continue(state, current_config, f"it was {prev.status} (existing_run=rerun starts it again)")
        if existing_run == "overwrite":
            return Decision("run", "existing_run=overwrite: deleting the interrupted run's files", previous="delete",
                            warn=True)
        return Decision("run", "existing_run=rerun: starting again; the interrupted run's files are kept",
                        previous="keep", warn=True)
    if not state.finished:
        return Decision("run", fresh, previous=keep)
    if existing_run == "continue":
        if ckpt_path:
            return Decision("run", "continuing the finished run", resume_from=ckpt_path, warn=True)
        if state.last is None:
            return Decision("refuse", f"existing_run=continue: {run_dir} holds a finished run but no "
                                      f"checkpoints/last.ckpt to continue from")
        return _continue(state, current_config, "existing_run=continue", schedule_may_change=True)
    if existing_run == "rerun":
        return Decision("run", "running again; the finished run's files are kept", previous="keep", warn=True)
    if existing_run == "overwrite":
        return Decision("run", "existing_run=overwrite: deleting the finished run's files", previous="delete",
                        warn=True)
    best = prev.metric("best.val/iou")
    about = f"status {prev.status}, step {prev.global_step}" + (f", best val/iou {best:.4f}" if best is not None else "")
    return Decision("refuse", (
        f"{run_dir} already holds a finished run ({about}). Say what to do with it: "
        "existing_run=continue (resume it from its checkpoints/last.ckpt), "
        "existing_run=rerun (train again here; its files are kept as checkpoints.previous-N/, metrics.previous-N.json), "
        "existing_run=overwrite (delete its files), or choose another hydra.run.dir."))


def _damaged_record(state: RunDirState, current_config: dict, *, multirun: bool, existing_run: str) -> Decision:
    """metrics.json cannot be read: what the dir held is unknown, so the user says what to do with it."""
    damaged = f"the run dir's metrics.json cannot be read ({state.record_error})"
    if multirun:
        return Decision("refuse", f"{damaged}. Repair or move that file, or re-run the sweep with "
                                  "resume_finished=false (the point starts again, its files kept as generation N).")
    if existing_run == "continue":
        if state.last is None:
            return Decision("refuse", f"existing_run=continue: {damaged} and there is no checkpoints/last.ckpt to "
                                      f"continue from. {FRESH_START}")
        return _continue(state, current_config, "existing_run=continue, its metrics.json unreadable",
                         schedule_may_change=True)
    if existing_run == "rerun":
        return Decision("run", f"existing_run=rerun: {damaged}; its files are kept", previous="keep", warn=True)
    if existing_run == "overwrite":
        return Decision("run", f"existing_run=overwrite: {damaged}; deleting its files", previous="delete", warn=True)
    return Decision("refuse", (
        f"{damaged}. Say what to do with the run dir: existing_run=continue (from its checkpoints/last.ckpt, when "
        "that is readable), existing_run=rerun (train again, its files kept as generation N), "
        "existing_run=overwrite (delete them), or repair the file."))


FRESH_START = ("existing_run=rerun starts this run again from step 0 and keeps the old files as generation N "
               "(checkpoints.previous-N/, ...); existing_run=overwrite starts again and deletes them")


def _continue(state: RunDirState, current_config: dict, why: str, schedule_may_change: bool = False) -> Decision:
    """Continue from the dir's last.ckpt, if it is readable and was written with this result config."""
    last = state.last
    if last.error:
        return Decision("refuse", f"cannot continue ({why}): {last.error}. {FRESH_START}")
    if last.config is None:
        return Decision("refuse", f"cannot continue ({why}): {last.path} holds no lara_config (not written by "
                                  f"src/train.py), so it cannot be checked against this config. {FRESH_START}")
    ignored = NOT_COMPARED + (SCHEDULE_KEYS if schedule_may_change else ())
    changes = [c for c in config_changes(last.config, current_config) if c.split(":", 1)[0] not in ignored]
    if changes:
        return Decision("refuse", f"cannot continue ({why}): {last.path} was written with another config: "
                                  f"{'; '.join(changes)}. Run it with the config it was made with, or: {FRESH_START}")
    return Decision("run", f"continuing from {last.path} at step {last.step}: {why}", resume_from=str(last.path),
                    warn=True)


def continues_own_last(state: RunDirState, ckpt_path) -> bool:
    """Whether `ckpt_path` (the checkpoint this run starts from, if any) is the dir's own last.ckpt."""
    return ckpt_path is not None and state.last is not None and Path(ckpt_path) == state.last.path


def earlier_wall_time_s(state: RunDirState, ckpt_path) -> float | None:
    """The wall time the dir's run recorded before, when this run continues the dir's own last.ckpt
    (each attempt records the total so far, so it covers every earlier attempt). None when not
    continuing that checkpoint, or when the earlier attempt recorded none (killed: status running)."""
    if not continues_own_last(state, ckpt_path) or state.record is None:
        return None
    return state.record.wall_time_s


def apply(decision: Decision, state: RunDirState, output_dir: Path) -> str | None:
    """Log the decision and move or delete the previous run's files (global rank zero only touches
    the dir). Returns the name of the generation the files were kept as, if any."""
    if decision.action == "skip":
        (log.warning if decision.warn else log.info)("skipping %s: %s", output_dir, decision.reason)
        return None
    if decision.action == "refuse":
        raise ExistingRunError(decision.reason)
    if decision.warn:
        log.warning("%s %s: %s", "continuing" if decision.resume_from else "re-running", output_dir, decision.reason)
    if rank_zero_only.rank != 0 or not state.files:
        return None
    if decision.previous == "delete":
        for name in state.files:
            p = output_dir / name
            shutil.rmtree(p) if p.is_dir() else p.unlink()
        return None
    if decision.previous == "keep":
        return keep_as_generation(output_dir, state.files)
    return None


def generation_name(name: str, n: int) -> str:
    """checkpoints -> checkpoints.previous-N; metrics.json -> metrics.previous-N.json."""
    stem, dot, suffix = name.partition(".")
    return f"{stem}.previous-{n}{dot}{suffix}"


def keep_as_generation(output_dir: Path, files) -> str:
    """Move `files` of the dir to the next free generation N (1, 2, ...); older ones stay as they are."""
    n = 1
    while any((output_dir / generation_name(name, k)).exists() for name in RUN_FILES for k in (n,)):
        n += 1
    for name in files:
        (output_dir / name).rename(output_dir / generation_name(name, n))
    log.warning("kept the previous run of %s as generation %d (%s)", output_dir, n,
                ", ".join(generation_name(name, n) for name in files))
    return f"previous-{n}"
