"""What a run does with the run dir it is given: the previous run found there, and why.

`decide()` is a pure function of the dir's state (`RunDirState.read`) and the config; `apply()`
carries the decision out, after train() has checked the config and built the model, so a run
that fails its checks has moved or rewritten nothing.

A single run into a dir that holds a finished run (status ok or capped) does what
`existing_run` says: refuse (the default), continue (resume it from its last.ckpt), rerun
(train again; the old files are kept as generation N: checkpoints.previous-N/,
metrics.previous-N.json, ...) or overwrite (delete them). A sweep point (multirun) follows
`resume_finished`: a finished point with the same result config is skipped, any other runs
again with the old files kept the same way. Nothing is deleted but by existing_run=overwrite.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from lightning.pytorch.utilities import rank_zero_only

from lara.training.record import RunRecord, config_changes

log = logging.getLogger(__name__)

EXISTING_RUN = ("refuse", "continue", "rerun", "overwrite")
# What a run leaves in its dir, other than .hydra/ and train.log (which Hydra owns and appends to).
RUN_FILES = ("checkpoints", "metrics.json", "metrics.csv", "hparams.yaml")


class ExistingRunError(RuntimeError):
    """The run dir holds a finished run and the config does not say what to do with it."""


@dataclass(frozen=True)
class RunDirState:
    """What a run dir holds before the run starts."""

    record: RunRecord | None  # its metrics.json, if readable
    files: tuple[str, ...]  # the RUN_FILES present (checkpoints/ only when not empty)

    @classmethod
    def read(cls, output_dir: Path) -> RunDirState:
        present = []
        for name in RUN_FILES:
            p = output_dir / name
            if p.is_file() or (p.is_dir() and any(p.iterdir())):
                present.append(name)
        return cls(RunRecord.read_if_any(output_dir / "metrics.json"), tuple(present))

    @property
    def finished(self) -> bool:
        return self.record is not None and self.record.finished


@dataclass(frozen=True)
class Decision:
    action: str  # run | skip (return the finished record) | refuse (raise ExistingRunError(reason))
    reason: str  # one line for the log, or the refusal
    previous: str = "leave"  # the previous run's files: leave | keep (as a numbered generation) | delete
    resume_from: str | None = None  # a checkpoint to resume (existing_run=continue)
    warn: bool = False  # the reason deserves a warning, not an info line


def decide(state: RunDirState, current_config: dict, *, multirun: bool, resume_finished: bool,
           existing_run: str, ckpt_path: str | None, run_dir: Path) -> Decision:
    """What to do with the previous run in `run_dir` (`ckpt_path`: the user resumes from that file)."""
    prev = state.record
    keep = "keep" if state.files and not ckpt_path else "leave"  # resuming keeps the dir as it is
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
        return Decision("run", "new run" if prev is None else f"previous run was {prev.status}", previous=keep)
    if not state.finished:
        return Decision("run", "new run" if prev is None else f"previous run was {prev.status}", previous=keep)
    if existing_run == "continue":
        last = run_dir / "checkpoints" / "last.ckpt"
        if not ckpt_path and not last.is_file():
            return Decision("refuse", f"existing_run=continue: {run_dir} holds a finished run but no "
                                      f"checkpoints/last.ckpt to continue from")
        return Decision("run", "continuing the finished run", resume_from=ckpt_path or str(last), warn=True)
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


def apply(decision: Decision, state: RunDirState, output_dir: Path) -> str | None:
    """Log the decision and move or delete the previous run's files (global rank zero only touches
    the dir). Returns the name of the generation the files were kept as, if any."""
    if decision.action == "skip":
        (log.warning if decision.warn else log.info)("skipping %s: %s", output_dir, decision.reason)
        return None
    if decision.action == "refuse":
        raise ExistingRunError(decision.reason)
    if decision.warn:
        log.warning("re-running %s: %s", output_dir, decision.reason)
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
