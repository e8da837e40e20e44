"""What a run does with the run dir it is given: the previous run found there, and why.

`decide()` is a pure function of the dir's state (`RunDirState.read`) and the config; `apply()`
carries the decision out. Nothing is moved before train() has checked the config.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from lightning.pytorch.utilities import rank_zero_only

from lara.training.record import RunRecord, config_changes

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunDirState:
    """What a run dir holds before the run starts."""

    record: RunRecord | None  # its metrics.json, if readable
    has_checkpoints: bool  # a non-empty checkpoints/

    @classmethod
    def read(cls, output_dir: Path) -> RunDirState:
        ckpts = output_dir / "checkpoints"
        return cls(RunRecord.read_if_any(output_dir / "metrics.json"), ckpts.is_dir() and any(ckpts.iterdir()))


@dataclass(frozen=True)
class Decision:
    action: str  # skip (return the finished record) | run (train here)
    reason: str  # one line for the log
    set_aside: bool = False  # move the previous run's checkpoints out of the way first
    warn: bool = False  # the reason deserves a warning, not an info line


def decide(state: RunDirState, current_config: dict, *, multirun: bool, resume_finished: bool,
           resuming: bool) -> Decision:
    """What to do with the previous run in a dir (`resuming`: the user gave ckpt_path)."""
    prev = state.record
    if multirun and resume_finished and prev is not None and prev.status == "ok":
        if prev.config is None:  # written before metrics.json recorded the config
            return Decision("skip", "it already finished, but its config was not recorded so it cannot be "
                                    "checked against this one; resume_finished=false reruns it", warn=True)
        changes = config_changes(prev.config, current_config)
        if not changes:
            return Decision("skip", "it already finished (status ok); resume_finished=false reruns it")
        more = f"; and {len(changes) - 5} more" if len(changes) > 5 else ""
        return Decision("run", f"its finished result was made with another config ({'; '.join(changes[:5])}{more})",
                        set_aside=state.has_checkpoints and not resuming, warn=True)
    return Decision("run", "new run", set_aside=state.has_checkpoints and not resuming)


def apply(decision: Decision, output_dir: Path) -> None:
    """Log the decision and move what it sets aside (global rank zero only touches the dir)."""
    if decision.action == "skip":
        (log.warning if decision.warn else log.info)("skipping %s: %s", output_dir, decision.reason)
        return
    if decision.warn:
        log.warning("re-running %s: %s", output_dir, decision.reason)
    if decision.set_aside and rank_zero_only.rank == 0:
        set_aside_checkpoints(output_dir)


def set_aside_checkpoints(output_dir: Path) -> None:
    """Move checkpoints/ of the previous run to checkpoints.previous/ (one generation kept).

    Left in place, the old files would sit beside the new ones (Lightning names the new
    last.ckpt `last-v1.ckpt`, and the old best keeps its name), so `eval.py ckpt_path=.../last.ckpt`
    would read the old run.
    """
    aside = output_dir / "checkpoints.previous"
    if aside.exists():
        shutil.rmtree(aside)
    (output_dir / "checkpoints").rename(aside)
    log.warning("moved the checkpoints of this point's previous run to %s", aside)
