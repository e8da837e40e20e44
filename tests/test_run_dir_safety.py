"""A run dir has one writer, its records stay true, and a stop says what a scheduler needs.

Two processes into one dir, a damaged metrics.json, the interrupted record against its
last.ckpt, SIGTERM during validation and test (exit 143, then the same metrics as an
uninterrupted run), a stopped joblib sweep whose workers end with it, the README's commands on the best checkpoint, one line for a user's error.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch

from helpers import REPO
from lara.run_lock import LOCK_NAME, RunDirBusy, acquire, hold_run_dir
from lara.records import RunRecord
from lara.training.resume import LastCheckpoint, RunDirState, decide
from lara.training.run import _exit_code

RUN = Path("/runs/x")
LAST = RUN / "checkpoints" / "last.ckpt"


# ----------------------------------------------------------------------------- the lock


def test_a_second_holder_is_refused_naming_the_dir_pid_and_host_and_the_lock_is_free_once_released(tmp_path):
    with hold_run_dir(tmp_path):
        with pytest.raises(RunDirBusy) as err:
            acquire(tmp_path)  # another open file description: flock refuses it as it would another process
        message = str(err.value)
        assert str(tmp_path) in message and f"pid {os.getpid()} on {socket.gethostname()}" in message
    os.close(acquire(tmp_path))  # released at the end of the block


@contextmanager
def held_by_another_process(run_dir: Path):
    """A process that holds the run dir's lock while the block runs, then is killed (SIGKILL); yields its pid."""
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from lara.run_lock import acquire; acquire(sys.argv[1]); print('held', flush=True); "
        "time.sleep(600)"), str(run_dir)], env={**os.environ, "PYTHONPATH": str(REPO / "src")},
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield holder.pid
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    with held_by_another_process(tmp_path) as pid:
        with pytest.raises(RunDirBusy, match=f"pid {pid} on "):
            acquire(tmp_path)
    os.close(acquire(tmp_path))  # the kernel dropped the dead holder's lock


# ----------------------------------------------------------------------------- a damaged record


def damaged_state(last=True) -> RunDirState:
    error = f"{RUN / 'metrics.json'}: not valid JSON (Expecting value: line 1 column 1 (char 0))"
    return RunDirState(None, ("checkpoints", "metrics.json"),
                       LastCheckpoint(LAST, step=20, config={"seed": 0}) if last else None, error)


def decision(state, existing_run="refuse", multirun=False, ckpt_path=None):
    return decide(state, {"seed": 0}, multirun=multirun, resume_finished=True, existing_run=existing_run,
                  ckpt_path=ckpt_path, run_dir=RUN)


def test_an_unreadable_record_is_never_taken_for_no_run(tmp_path):
    (tmp_path / "metrics.json").write_text('{"status": "ok", "overr')  # cut mid-write
    state = RunDirState.read(tmp_path)
    assert state.record is None and str(tmp_path / "metrics.json") in state.record_error
    refused = decision(state)
    assert refused.action == "refuse" and str(tmp_path / "metrics.json") in refused.reason
    assert "existing_run=continue" in refused.reason and "existing_run=rerun" in refused.reason


def test_the_user_says_what_to_do_with_a_damaged_record():
    assert decision(damaged_state(), "continue").resume_from == str(LAST)
    assert decision(damaged_state(last=False), "continue").action == "refuse"
    assert decision(damaged_state(), "rerun").previous == "keep"
    assert decision(damaged_state(), "overwrite").previous == "delete"
    sweep = decision(damaged_state(), multirun=True)
    assert sweep.action == "refuse" and "resume_finished=false" in sweep.reason
    assert decision(damaged_state(), ckpt_path="last").resume_from == str(LAST)  # "whatever the dir's status"


def test_exit_codes_a_scheduler_reads():
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    assert _exit_code(SIGTERMException()) == 143  # Lightning's loops raise it without a code
    assert _exit_code(SIGTERMException(143)) == 143
    assert _exit_code(KeyboardInterrupt()) == 130
    assert _exit_code(SystemExit(-1)) == -1 and _exit_code(SystemExit(None)) == 1


# ----------------------------------------------------------------------------- real processes

# 8 training samples, batch 2: 4 steps an epoch, a validation (and last.ckpt) at every epoch end.
TINY = ["experiment=tiny", "logger=csv", "trainer.max_epochs=4", "trainer.max_steps=16", "data.num_val=8",
        "trainer.deterministic=true"]


def start(args, cwd, script="train.py"):
    env = {"WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd),
           "PYTHONPATH": f"{REPO / 'src'}:{REPO / 'tests'}"}
    return subprocess.Popen([sys.executable, str(REPO / "src" / script), *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc, timeout=300) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def files_of(run: Path) -> dict:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*"))
            if p.is_file() and p.name not in ("train.log", LOCK_NAME) and ".hydra" not in p.parts}


def record(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


def ckpt(run: Path, name="last.ckpt") -> dict:
    return torch.load(run / "checkpoints" / name, weights_only=True, map_location="cpu")


@pytest.mark.slow  # three CLI runs
def test_a_second_process_into_a_held_dir_is_refused_at_once_and_touches_nothing(tmp_path):
    run = tmp_path / "r"
    code, out, err = finish(start([*TINY, f"hydra.run.dir={run}"], tmp_path))
    assert code == 0, err[-3000:]
    before = files_of(run)
    with held_by_another_process(run) as pid:
        t0 = time.time()
        for extra in ([], ["existing_run=rerun"], ["existing_run=overwrite"]):  # whatever existing_run says
            code, out, err = finish(start([*TINY, f"hydra.run.dir={run}", *extra], tmp_path))
            assert code == 1 and f"is in use by another run (pid {pid} on {socket.gethostname()}" in err, err
            assert "Traceback" not in err
        print(f"three refusals in {time.time() - t0:.1f} s")
        assert files_of(run) == before


@pytest.mark.slow  # two CLI runs at once
def test_the_same_command_twice_at_once_trains_once(tmp_path):
    args = [*TINY, "data.num_train=40", "trainer.max_epochs=3", "trainer.max_steps=30", "hydra.run.dir=d"]
    first, second = start(args, tmp_path), start(args, tmp_path)
    results = [finish(first), finish(second)]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 1], [(c, e[-2000:]) for c, _, e in results]
    refused = next(e for c, _, e in results if c == 1)
    assert "is in use by another run" in refused and str(tmp_path / "d") in refused
    run = tmp_path / "d"
    assert record(run)["status"] == "ok" and record(run)["global_step"] == 30
    steps = [line.split(",") for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    logged = [int(r[header.index("step")]) for r in steps if r[header.index("train/loss")]]
    assert len(logged) == len(set(logged)) == 30  # every training step once
    assert not list((run / "checkpoints").glob("*-v1.ckpt"))
    assert not list(run.glob("*previous*"))


@pytest.mark.slow  # a CLI run, killed, and continued
def test_an_interrupted_record_says_what_its_last_checkpoint_holds(tmp_path):
    run = tmp_path / "k"
    proc = start([*TINY, "trainer.max_epochs=1000", "trainer.max_steps=4000", f"hydra.run.dir={run}"], tmp_path)
    end = time.time() + 180
    while time.time() < end:  # until the record names a checkpoint (written right after the file)
        try:
            if record(run).get("checkpoint_last"):
                break
        except (OSError, ValueError):
            pass
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed, last = record(run), ckpt(run)
    assert killed["status"] == "running"
    assert (killed["global_step"], killed["epochs"]) == (last["global_step"], last["epoch"]) and last["global_step"] >= 4
    assert killed["wall_time_s"] > 0 and killed["checkpoint_last"] == str(run / "checkpoints" / "last.ckpt")

    # continued with a short schedule: the first attempt's time up to its checkpoint is counted
    code, out, err = finish(start([*TINY, "trainer.max_epochs=1000", f"trainer.max_steps={last['global_step'] + 4}",
                                   f"hydra.run.dir={run}", "ckpt_path=last"], tmp_path))
    assert code == 0, err[-3000:]
    assert record(run)["continued_from"]["earlier_wall_time_s"] == pytest.approx(killed["wall_time_s"])


@pytest.mark.slow  # four CLI runs
@pytest.mark.parametrize("stage", ["validate", "test"])
def test_sigterm_during_validation_or_test_exits_143_and_the_continued_run_ends_as_the_uninterrupted_one(
        tmp_path, stage):
    marker = tmp_path / "fired"

    def args(run):  # min_step 8: the signal comes in the second validation, after step 4's last.ckpt
        return [*TINY, f"hydra.run.dir={run}", f"+callbacks.extra.sig._target_=helpers.signals.SigtermDuring",
                f"+callbacks.extra.sig.stage={stage}", f"+callbacks.extra.sig.marker={marker}",
                "+callbacks.extra.sig.min_step=8"]

    code, out, err = finish(start(args(tmp_path / "cut"), tmp_path))
    assert code == 143, err[-3000:]
    assert marker.exists()
    cut = record(tmp_path / "cut")
    last = ckpt(tmp_path / "cut")
    assert cut["status"] == "interrupted"
    assert (cut["global_step"], cut["epochs"]) == (last["global_step"], last["epoch"])
    assert cut["global_step"] == (4 if stage == "validate" else 16)
    # the one line (Hydra's job log goes to stdout)
    assert f"re-running the command continues from {tmp_path / 'cut' / 'checkpoints' / 'last.ckpt'}" in out, out[-2000:]

    code, out, err = finish(start(args(tmp_path / "cut"), tmp_path))  # the same command again
    assert code == 0, err[-3000:]
    code, out, err = finish(start(args(tmp_path / "whole"), tmp_path))  # marker there: never signalled
    assert code == 0, err[-3000:]
    a, b = record(tmp_path / "whole"), record(tmp_path / "cut")
    assert b["status"] == "ok" and b["global_step"] == a["global_step"] == 16
    for section in ("best", "final", "test"):
        assert b[section] == a[section], section


@pytest.mark.slow  # a tiny run, then eval.py and attention.py on its best checkpoint
def test_the_readme_commands_take_the_best_checkpoint_as_it_is_named(tmp_path):
    code, out, err = finish(start(["experiment=tiny", "hydra.run.dir=r"], tmp_path))
    assert code == 0, err[-3000:]
    best = Path(record(tmp_path / "r")["checkpoint_best"])
    assert best.name.startswith("best-epoch") and "=" not in best.name
    code, out, err = finish(start([f"ckpt_path={best}", "hydra.run.dir=e"], tmp_path, "eval.py"))
    assert code == 0, err[-3000:]
    assert json.loads((tmp_path / "e" / "metrics.json").read_text())["checkpoint"] == str(best)
    code, out, err = finish(start([f"ckpt_path={best}", "num_samples=2", "num_plot_samples=1", "hydra.run.dir=a"],
                                  tmp_path, "attention.py"))
    assert code == 0, err[-3000:]
    # a name of the old kind ("epoch=0") works quoted, as the README says
    old = best.with_name("best-epoch=0-step=4.ckpt")
    old.write_bytes(best.read_bytes())
    code, out, err = finish(start([f'ckpt_path="{old}"', "hydra.run.dir=e2"], tmp_path, "eval.py"))
    assert code == 0, err[-3000:]


@pytest.mark.slow  # one tiny run, then one process per bad command
def test_each_user_error_is_one_line_without_a_traceback(tmp_path):
    code, out, err = finish(start(["experiment=tiny", "hydra.run.dir=r"], tmp_path))
    assert code == 0, err[-3000:]
    run = tmp_path / "r"
    (tmp_path / "afile").write_text("")
    edited = run / "checkpoints" / "edited.ckpt"
    state = ckpt(run)
    state["lara_config"]["latents"]["N"] = 16  # the stored config no longer describes the weights
    state["lara_config"]["model"]["num_latents"] = 16
    torch.save(state, edited)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "metrics.json").write_text("{not json")
    cases = [
        ("train.py", ["experiment=tiny", f"data.cache_dir={tmp_path / 'afile'}"], "is a file"),
        ("train.py", ["data=nuscenes"], "data.dataroot=???: must be set"),
        ("train.py", ["experiment=tiny", "latents.N=100000"], "latents.N=100000: the attention of one training step"),
        ("train.py", ["experiment=tiny", "trainer.max_steps=-1", "trainer.max_epochs=null"], "has no end"),
        ("eval.py", [f"ckpt_path={edited}"], f"ckpt_path: {edited} does not match the model its own config builds"),
        ("eval.py", [f"ckpt_path={tmp_path / 'missing.ckpt'}"], "ckpt_path: no checkpoint file at"),
        ("train.py", ["experiment=tiny", f"hydra.run.dir={damaged}"], f"{damaged / 'metrics.json'}: not valid JSON"),
    ]
    for script, args, message in cases:
        code, out, err = finish(start(args, tmp_path, script))
        assert code == 1 and message in err, (script, args, err[-3000:])
        assert "Traceback" not in err and "Traceback" not in out, (script, args, err[-3000:])


def _alive(pid: int) -> bool:
    """A process that still runs (a zombie, dead but not yet reaped by its new parent, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow  # a joblib sweep in a subprocess, stopped twice
@pytest.mark.parametrize("stopped", ["every process", "the sweep's process alone"])
def test_a_stopped_joblib_sweep_ends_its_points_and_starts_no_other(tmp_path, stopped):
    """SIGTERM to the whole sweep (scancel, timeout, kill -- -PGID), or to its own process alone:
    the two running points are recorded interrupted, their workers end, and no third point starts.
    loky catches a task's SystemExit and hands the worker its next point, and a worker whose parent
    died trains on, orphaned: both happened on this machine before the workers ended themselves."""
    sweep = tmp_path / "sweep"
    args = ["-m", "experiment=tiny", "launcher=joblib", "hydra.launcher.n_jobs=2", "seed=0,1,2,3", "logger=none",
            "trainer.max_epochs=1000", "trainer.max_steps=4000", "trainer.enable_progress_bar=false",
            f"hydra.sweep.dir={sweep}"]
    env = {"WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
           "PYTHONPATH": str(REPO / "src")}
    with open(tmp_path / "log", "w") as log:  # a file, not a pipe: nobody reads a pipe while it trains
        proc = subprocess.Popen([sys.executable, str(REPO / "src" / "train.py"), *args], cwd=tmp_path, env=env,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    workers: dict[str, int] = {}
    try:
        end = time.time() + 300
        while len(workers) < 2:  # both points running: a record that says so, and the lock's pid
            assert proc.poll() is None and time.time() < end, (tmp_path / "log").read_text()[-3000:]
            for run in sweep.glob("*seed=*"):
                try:
                    if record(run)["status"] == "running":
                        workers[run.name] = json.loads((run / LOCK_NAME).read_text())["pid"]
                except (OSError, ValueError, KeyError):
                    pass  # not written yet
            time.sleep(0.2)
        if stopped == "every process":
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        end = time.time() + 120
        while any(_alive(pid) for pid in workers.values()) and time.time() < end:
            time.sleep(0.2)
        still = [name for name, pid in workers.items() if _alive(pid)]
        assert not still, f"the workers of {still} still train after the sweep was stopped"
        runs = {run.name: record(run)["status"] for run in sweep.glob("*seed=*") if (run / "metrics.json").is_file()}
        assert runs == dict.fromkeys(workers, "interrupted"), (runs, (tmp_path / "log").read_text()[-3000:])
    finally:
        for pid in workers.values():  # a failed test leaves no process training
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_checkpoint_that_changed_between_the_decision_and_the_load_is_refused():
    from types import SimpleNamespace

    from lara.config_checks import ConfigError
    from lara.training.checkpoints import ResumeState

    loop = SimpleNamespace(restarted_on_epoch_end=False)
    trainer = SimpleNamespace(fit_loop=loop, ckpt_path=str(LAST), global_step=40, current_epoch=3)
    with pytest.raises(ConfigError, match=f"{LAST} changed after this run chose to continue from it: it held step 30, "
                                          "it now holds step 40"):
        ResumeState(expected_step=30).on_train_start(trainer, None)
    ResumeState(expected_step=40).on_train_start(trainer, None)  # the file it decided on
    ResumeState().on_train_start(trainer, None)  # a user's own ckpt_path: nothing to compare


@pytest.mark.parametrize("multirun", [True, False])
def test_a_refused_run_says_so_in_its_log_when_it_is_refused(tmp_path, caplog, multirun):
    """A sweep's point into a held dir logs the refusal at once (Hydra's basic launcher would keep
    the exception until the sweep ends), and touches nothing; a single run leaves the message to
    Hydra, which prints the exception (logged too, it would show twice)."""
    from helpers import hydra_job
    from lara.run_lock import RunDirBusy, acquire
    from lara.training.run import train

    run = tmp_path / "held"
    fd = acquire(run)  # a second open file of the lock: refused as another process would be
    try:
        with hydra_job([*TINY, f"hydra.run.dir={run}"], run, multirun=multirun) as cfg, caplog.at_level("ERROR"):
            with pytest.raises(RunDirBusy, match="is in use by another run"):
                train(cfg)
    finally:
        os.close(fd)
    logged = [r for r in caplog.records if r.levelname == "ERROR" and "is in use by another run" in r.getMessage()]
    assert len(logged) == (1 if multirun else 0)
    assert sorted(p.name for p in run.iterdir()) == [LOCK_NAME]
