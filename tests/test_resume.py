"""Interrupted runs continue: the decision, Lightning's stopping rules, a real SIGKILL and SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from helpers import REPO, compose
from lara.data.datamodule import BevDataModule, EpochShuffle
from lara.training.checkpoints import CheckpointOnSigterm, ResumeState, checkpoint_callbacks
from lara.training.module import BEST_MONITOR
from lara.records import RunRecord
from lara.training.resume import LastCheckpoint, RunDirState, decide, earlier_wall_time_s

RUN = Path("/runs/x")
LAST = RUN / "checkpoints" / "last.ckpt"


def decision(state, config=None, multirun=False, resume_finished=True, existing_run="refuse", ckpt_path=None):
    return decide(state, {"seed": 0} if config is None else config, multirun=multirun, resume_finished=resume_finished,
                  existing_run=existing_run, ckpt_path=ckpt_path, run_dir=RUN)


def interrupted(status="running", **last):
    last = {"step": 20, "config": {"seed": 0, "ckpt_path": None}, **last}
    return RunDirState(RunRecord(status=status), ("checkpoints", "metrics.json"), LastCheckpoint(LAST, **last))


@pytest.mark.parametrize("status", ["running", "interrupted"])
@pytest.mark.parametrize("multirun", [False, True])
def test_an_interrupted_run_continues_from_its_last_checkpoint(status, multirun):
    d = decision(interrupted(status), multirun=multirun)
    assert d.action == "run" and d.resume_from == str(LAST) and d.previous == "leave" and "step 20" in d.reason


def test_a_fresh_start_of_an_interrupted_run_is_asked_for_and_keeps_or_deletes_the_old_files():
    assert decision(interrupted(), existing_run="rerun").previous == "keep"
    assert decision(interrupted(), existing_run="overwrite").previous == "delete"
    d = decision(interrupted(), multirun=True, resume_finished=False)
    assert d.resume_from is None and d.previous == "keep"
    failed = RunDirState(RunRecord(status="failed"), ("checkpoints",), LastCheckpoint(LAST, 4, {"seed": 0}))
    assert decision(failed).resume_from is None and decision(failed).previous == "keep"  # an error: train again


def test_a_checkpoint_of_another_config_or_a_truncated_one_is_refused_naming_file_and_keys():
    d = decision(interrupted(config={"seed": 1, "latents.N": 8}), config={"seed": 0, "latents.N": 16})
    assert d.action == "refuse" and str(LAST) in d.reason
    assert "seed: 1 -> 0" in d.reason and "latents.N: 8 -> 16" in d.reason and "existing_run=rerun" in d.reason
    d = decision(interrupted(error=f"ckpt_path: {LAST} is not a readable checkpoint (EOFError)"))
    assert d.action == "refuse" and "not a readable checkpoint" in d.reason and "existing_run=overwrite" in d.reason


def test_a_continued_run_counts_the_wall_time_its_dir_recorded_before():
    state = RunDirState(RunRecord(status="interrupted", wall_time_s=100.0), ("checkpoints", "metrics.json"),
                        LastCheckpoint(LAST, 20, {"seed": 0, "ckpt_path": None}))
    assert earlier_wall_time_s(state, decision(state).resume_from) == 100.0
    assert earlier_wall_time_s(state, decision(state, existing_run="rerun").resume_from) is None  # a fresh start
    assert earlier_wall_time_s(state, "/elsewhere/last.ckpt") is None  # resuming another file
    killed = interrupted("running")  # a killed run recorded no wall time
    assert decision(killed).resume_from == str(LAST) and earlier_wall_time_s(killed, decision(killed).resume_from) is None


def test_ckpt_path_last():
    assert decision(interrupted(), ckpt_path="last").resume_from == str(LAST)
    finished = RunDirState(RunRecord(status="ok"), ("checkpoints",), LastCheckpoint(LAST, 20, {"trainer.max_steps": 20}))
    longer = decision(finished, config={"trainer.max_steps": 40}, ckpt_path="last")  # train on: the schedule may change
    assert longer.resume_from == str(LAST)
    d = decision(RunDirState(None, ()), ckpt_path="last")
    assert d.action == "refuse" and f"there is no {LAST}" in d.reason



@pytest.fixture(autouse=True)
def in_tmp_dir(tmp_path, monkeypatch):
    """Trainers built here without a root dir write checkpoints/ into the working directory."""
    monkeypatch.chdir(tmp_path)

# ---------------------------------------------------------------- Lightning's stopping rules


class Toy(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.w = torch.nn.Linear(1, 1)
        self.val_steps = []

    def training_step(self, batch, batch_idx):
        return self.w(batch[0]).pow(2).mean()

    def validation_step(self, batch, batch_idx):
        self.log("val/iou", self.w(batch[0]).mean())
        self.log(BEST_MONITOR, self.w(batch[0]).mean())  # what the project's best checkpoint monitors

    def on_validation_epoch_end(self):
        self.val_steps.append(self.global_step)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)

    def train_dataloader(self):
        return DataLoader(TensorDataset(torch.randn(20, 1)), batch_size=2, shuffle=True)  # 10 steps an epoch

    def val_dataloader(self):
        return DataLoader(TensorDataset(torch.randn(4, 1)), batch_size=2)


class Die(L.Callback):
    def __init__(self, step):
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            raise RuntimeError("killed")


def toy_fit(tmp_path, max_epochs, max_steps, die_at=None, ckpt_path=None):
    best, last = checkpoint_callbacks(tmp_path)
    callbacks = [best, last, ResumeState()] + ([Die(die_at)] if die_at is not None else [])
    trainer = L.Trainer(max_epochs=max_epochs, max_steps=max_steps, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, num_sanity_val_steps=0, callbacks=callbacks)
    module = Toy()
    try:
        trainer.fit(module, ckpt_path=ckpt_path, weights_only=True)
    except RuntimeError as e:
        assert str(e) == "killed"
    return trainer, module


@pytest.mark.parametrize("max_epochs, max_steps, die_at", [
    (4, 40, 10),   # both rules at the same step (the case that ended at step 30 of 40)
    (4, 100, 20),  # max_epochs stops a run that also sets max_steps
    (10, 25, 10),  # max_steps stops mid-epoch
    (3, -1, 10),   # max_epochs only
])
def test_a_run_continued_from_an_epoch_end_checkpoint_stops_where_the_uninterrupted_one_does(
        tmp_path, max_epochs, max_steps, die_at):
    whole, whole_module = toy_fit(tmp_path / "whole", max_epochs, max_steps)
    toy_fit(tmp_path / "cut", max_epochs, max_steps, die_at=die_at)
    last = tmp_path / "cut" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == die_at
    continued, module = toy_fit(tmp_path / "cont", max_epochs, max_steps, ckpt_path=last)
    assert (continued.global_step, continued.current_epoch) == (whole.global_step, whole.current_epoch)
    # the loggers' step (Lightning replays the restored epoch's end, counting its last batch again)
    assert continued.fit_loop.epoch_loop._batches_that_stepped == whole.fit_loop.epoch_loop._batches_that_stepped
    assert module.val_steps == [s for s in whole_module.val_steps if s > die_at]


# ---------------------------------------------------------------- SLURM: submitit's signal


class Signal(L.Callback):
    def __init__(self, step, signum):
        self.step, self.signum = step, signum

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            os.kill(os.getpid(), self.signum)  # as SLURM does signal_delay_s before the time limit


def test_submitits_signal_writes_last_ckpt_after_the_batch_then_submitit_requeues_the_point(tmp_path, monkeypatch):
    """The real submitit job-side handlers (SlurmJobEnvironment._handle_signals) and the Hydra launcher's
    checkpoint(); only `scontrol requeue` is replaced."""
    from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher
    from submitit.core.utils import DelayedSubmission, JobPaths
    from submitit.slurm.slurm import SlurmJobEnvironment

    job = tmp_path / "job"
    job.mkdir()
    for key, value in {"SUBMITIT_FOLDER": str(job), "SLURM_JOB_ID": "7", "SLURM_PROCID": "0"}.items():
        monkeypatch.setenv(key, value)
    last = tmp_path / "last.ckpt"
    requeued = []
    monkeypatch.setattr(SlurmJobEnvironment, "_requeue", lambda self, countdown: requeued.append(
        (countdown, torch.load(last, weights_only=True)["global_step"])))
    point = DelayedSubmission(SlurmLauncher(), ["latents.N=64"], "hydra.sweep.dir", 0, "job_id_for_0", {})
    point.set_timeout(720, 3)  # hydra.launcher.timeout_min, max_num_timeout
    usr = SlurmJobEnvironment._usr_sig()
    saved = {s: signal.getsignal(s) for s in (usr, signal.SIGTERM, signal.SIGCONT)}
    try:
        SlurmJobEnvironment()._handle_signals(JobPaths(job, job_id="7"), point)
        trainer = L.Trainer(max_epochs=4, max_steps=40, logger=False, enable_progress_bar=False,
                            enable_model_summary=False, num_sanity_val_steps=0,
                            callbacks=[CheckpointOnSigterm(last), Signal(13, usr)])
        with pytest.raises(SystemExit) as stop:
            trainer.fit(Toy())
        assert signal.getsignal(usr).__func__.__name__ == "checkpoint_and_try_requeue"  # given back
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert stop.value.code == -1  # submitit's exit after the requeue; train() records status interrupted
    # signalled during the batch of step 13: last.ckpt holds step 14, written before the requeue;
    # a preemption (not a time-out) leaves the countdown of time-outs at 3
    assert requeued == [(3, 14)]
    resubmitted = DelayedSubmission.load(JobPaths(job, job_id="7").submitted_pickle)  # what the requeued job runs
    assert isinstance(resubmitted.function, SlurmLauncher) and resubmitted.args[0] == ["latents.N=64"]


# ---------------------------------------------------------------- W&B


def test_a_continued_run_logs_to_the_same_offline_wandb_run(tmp_path, monkeypatch):
    from lara.training.build import build_logger
    from lara.training.fit import finish_wandb

    for key in ("HOME", "WANDB_DIR", "WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(key, str(tmp_path / "home"))
    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg = compose(["experiment=tiny", "logger=wandb"])
    ids = []
    for attempt in range(2):  # the first attempt, then the continued one in the same run dir
        logger = build_logger(cfg, tmp_path / "run", {})
        ids.append(logger.experiment.id)
        finish_wandb()
    assert ids[0] == ids[1] == (tmp_path / "run" / "wandb_run_id").read_text().strip()
    # two offline segments of one run: `wandb sync <run dir>/wandb/` uploads them in start order
    segments = sorted((tmp_path / "run" / "wandb").glob("offline-run-*"))
    # (named offline-run-<time>-<id>, and -<id>-1 when both started in the same second)
    assert len(segments) == 2 and all(f"-{ids[0]}" in d.name for d in segments)


# ---------------------------------------------------------------- the training order


class Numbers(BevDataModule):
    def make_dataset(self, split):
        return TensorDataset(torch.arange(20))


def numbers(shuffle_seed):
    return Numbers(grid={"x_min": -10, "x_max": 10, "y_min": -10, "y_max": 10, "resolution": 1.0}, batch_size=2,
                   shuffle_seed=shuffle_seed)


def test_an_epochs_training_order_depends_only_on_the_seed_and_the_epoch():
    def order(sampler, epoch):
        sampler.set_epoch(epoch)
        torch.rand(3)  # other draws of the global RNG change nothing
        return list(sampler)

    data = range(20)
    a, b = EpochShuffle(data, seed=0), EpochShuffle(data, seed=0)
    in_order = {e: order(a, e) for e in (0, 1, 2)}
    assert {e: order(b, e) for e in (2, 0, 1)} == in_order  # whatever came before (a continued run)
    assert in_order[0] != in_order[1] and sorted(in_order[1]) == list(data)
    assert order(EpochShuffle(data, seed=1), 0) not in (in_order[0], in_order[1])  # not seed + epoch


def test_making_the_training_iterator_draws_nothing_from_the_global_rng():
    loader = numbers(shuffle_seed=5).train_dataloader()
    assert isinstance(loader.sampler, EpochShuffle) and loader.sampler.seed == 5
    state = torch.get_rng_state()
    first = [int(i) for batch in loader for i in batch[0]]
    assert torch.equal(torch.get_rng_state(), state)
    assert [int(i) for batch in numbers(shuffle_seed=5).train_dataloader() for i in batch[0]] == first


# ---------------------------------------------------------------- real processes


def start(args, cwd, env_extra=None):
    env = {"WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd),
           "PYTHONPATH": str(REPO / "src"), **(env_extra or {})}
    return subprocess.Popen([sys.executable, str(REPO / "src" / "train.py"), *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_checkpoint(path: Path, proc, timeout=120) -> int:
    """The step of the first last.ckpt the run writes (Lightning writes it atomically)."""
    end = time.time() + timeout
    while time.time() < end:
        if path.is_file():
            try:
                return int(torch.load(path, weights_only=True, map_location="cpu")["global_step"])
            except Exception:  # noqa: BLE001 - replaced while we read it
                pass
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before its first checkpoint:\n{proc.stdout.read()[-3000:]}")
        time.sleep(0.02)
    raise AssertionError("no checkpoint in time")


def val_ious(record: dict) -> dict:
    return {h["step"]: h["val/iou"] for h in record["history"]}


# 8 training samples, batch 2: 4 steps an epoch, a validation (and last.ckpt) at every epoch end.
TINY = ["experiment=tiny", "logger=csv", "trainer.max_epochs=4", "trainer.max_steps=16", "run_test=false",
        "data.num_val=8", "trainer.deterministic=true"]


@pytest.mark.slow  # three CLI runs, ~35 s
def test_a_run_killed_after_its_first_checkpoint_and_continued_ends_as_the_uninterrupted_one(tmp_path):
    whole = start([*TINY, "hydra.run.dir=whole"], tmp_path)
    assert whole.wait(timeout=300) == 0, whole.stdout.read()[-3000:]

    cut = start([*TINY, "hydra.run.dir=cut"], tmp_path)
    step = wait_for_checkpoint(tmp_path / "cut" / "checkpoints" / "last.ckpt", cut)
    cut.send_signal(signal.SIGKILL)
    cut.wait()
    assert json.loads((tmp_path / "cut" / "metrics.json").read_text())["status"] == "running"
    killed_at = torch.load(tmp_path / "cut" / "checkpoints" / "last.ckpt", weights_only=True)["global_step"]
    assert step >= 4 and killed_at < 16

    again = start([*TINY, "hydra.run.dir=cut"], tmp_path)  # the same command again
    out = again.communicate(timeout=300)[0]
    assert again.returncode == 0, out[-3000:]
    assert f"continuing from step {killed_at}" in out

    a = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    b = json.loads((tmp_path / "cut" / "metrics.json").read_text())
    assert b["status"] == "ok" and b["global_step"] == a["global_step"] == 16 and b["epochs"] == a["epochs"]
    assert b["continued_from"]["step"] == killed_at
    ious_a, ious_b = _ious(tmp_path / "whole"), _ious(tmp_path / "cut")
    print("val/iou per step, uninterrupted:", ious_a)
    print("val/iou per step, continued:    ", ious_b)
    print("csv", _csv_ious(tmp_path / "whole"), _csv_ious(tmp_path / "cut"))
    assert list(ious_a) == list(ious_b) == [4, 8, 12, 16]
    for s in ious_a:
        assert abs(ious_a[s] - ious_b[s]) <= 1e-6, (s, ious_a[s], ious_b[s])
    assert _csv_ious(tmp_path / "whole") == _csv_ious(tmp_path / "cut")
    # metrics.csv: the first segment kept, one row set per step
    rows = (tmp_path / "cut" / "metrics.csv").read_text().splitlines()
    assert rows[0] == (tmp_path / "whole" / "metrics.csv").read_text().splitlines()[0]
    assert len(rows) == len((tmp_path / "whole" / "metrics.csv").read_text().splitlines())


def _ious(run_dir: Path) -> dict:
    """val/iou at every validation's global step: the run's history, as its last.ckpt holds it."""
    history = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)["lara_history"]
    return {h["step"]: float(h["val/iou"]) for h in history}


def _csv_ious(run_dir: Path) -> dict:
    """val/iou by the logger's step column of metrics.csv."""
    import csv

    with open(run_dir / "metrics.csv", newline="") as f:
        return {int(r["step"]): r["val/iou"] for r in csv.DictReader(f) if r.get("val/iou")}


@pytest.mark.slow  # a CLI run
def test_sigterm_writes_a_checkpoint_records_interrupted_and_the_continued_run_counts_both_attempts(tmp_path):
    args = ["experiment=tiny", "logger=none", "trainer.max_epochs=1000", "trainer.max_steps=4000", "hydra.run.dir=t"]
    proc = start(args, tmp_path)
    first = wait_for_checkpoint(tmp_path / "t" / "checkpoints" / "last.ckpt", proc)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode != 0, out[-2000:]
    record = json.loads((tmp_path / "t" / "metrics.json").read_text())
    assert record["status"] == "interrupted", record["error"]
    saved = torch.load(tmp_path / "t" / "checkpoints" / "last.ckpt", weights_only=True)["global_step"]
    assert saved > first and "SIGTERM: saved" in out

    # Continued (a shorter schedule, so it ends soon): its wall time is both attempts'.
    more = start([*args, f"trainer.max_steps={saved + 2}", "ckpt_path=last"], tmp_path)
    out = more.communicate(timeout=300)[0]
    assert more.returncode == 0, out[-3000:]
    continued = json.loads((tmp_path / "t" / "metrics.json").read_text())
    earlier = record["wall_time_s"]
    assert continued["status"] == "ok" and continued["continued_from"]["earlier_wall_time_s"] == pytest.approx(earlier)
    assert continued["wall_time_s"] - earlier >= continued["fit_time_s"] > 0
    # its speed is this attempt's: the 2 steps it trained (not the run's whole count) over its fit time
    assert continued["continued_from"]["step"] == saved and continued["global_step"] == saved + 2
    assert continued["train_samples_per_s"] == pytest.approx(2 * continued["total_batch"] / continued["fit_time_s"])
    # started_at / ended_at are each attempt's own: the busy time a sweep page merges
    assert record["started_at"] <= record["ended_at"] <= continued["started_at"] <= continued["ended_at"]
