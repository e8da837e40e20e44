"""A run dir is never silently destroyed: the resume decision, and re-runs into real dirs."""

import json
from pathlib import Path

import pytest

from lara.records import RunRecord
from lara.training.resume import Decision, RunDirState, decide, generation_name
from helpers import run_cli

FINISHED = RunDirState(RunRecord(status="ok", config={"seed": 0}), ("checkpoints", "metrics.json"))


def decision(state=FINISHED, config=None, multirun=False, resume_finished=True, existing_run="refuse", ckpt_path=None):
    return decide(state, {"seed": 0} if config is None else config, multirun=multirun, resume_finished=resume_finished,
                  existing_run=existing_run, ckpt_path=ckpt_path, run_dir=Path("/runs/x"))


def test_a_single_run_into_a_finished_dir_is_refused_with_the_options():
    d = decision()
    assert d.action == "refuse" and "/runs/x already holds a finished run (status ok" in d.reason
    assert all(f"existing_run={o}" in d.reason for o in ("continue", "rerun", "overwrite"))


@pytest.mark.parametrize("existing_run, previous", [("rerun", "keep"), ("overwrite", "delete")])
def test_rerun_keeps_and_overwrite_deletes(existing_run, previous):
    assert decision(existing_run=existing_run) == Decision(
        "run", decision(existing_run=existing_run).reason, previous=previous, warn=True)


def test_continue_needs_a_checkpoint_to_continue_from():
    assert decision(existing_run="continue").action == "refuse"  # /runs/x/checkpoints/last.ckpt does not exist
    d = decision(existing_run="continue", ckpt_path="/a/last.ckpt")
    assert d.action == "run" and d.resume_from == "/a/last.ckpt" and d.previous == "leave"


def test_an_unfinished_dir_runs_and_keeps_what_it_holds():
    failed = RunDirState(RunRecord(status="failed"), ("checkpoints",))
    assert decision(failed).action == "run" and decision(failed).previous == "keep"
    assert decision(RunDirState(None, ())).previous == "leave"  # nothing to keep
    assert decision(failed, ckpt_path="/a/last.ckpt").previous == "leave"  # resuming: the dir stays as it is


def test_sweep_points_follow_resume_finished():
    assert decision(multirun=True).action == "skip"
    changed = decision(multirun=True, config={"seed": 1})
    assert changed.action == "run" and changed.previous == "keep" and "seed: 0 -> 1" in changed.reason
    assert decision(multirun=True, resume_finished=False).action == "run"
    no_config = RunDirState(RunRecord(status="ok"), ())
    assert decision(no_config, multirun=True).action == "skip"


def test_generation_names():
    assert generation_name("checkpoints", 2) == "checkpoints.previous-2"
    assert generation_name("metrics.json", 1) == "metrics.previous-1.json"


def test_reruns_into_a_finished_dir_lose_nothing(tmp_path):
    run = tmp_path / "r"
    base = ["experiment=tiny", "logger=none", "trainer.enable_progress_bar=false", f"hydra.run.dir={run}"]

    def files():
        # run.lock names its last holder: each process writes its pid there
        return {str(p.relative_to(run)): p.read_bytes() for p in run.rglob("*") if p.is_file()
                and p.name not in ("train.log", "run.lock") and ".hydra" not in p.parts}

    run_cli(base, tmp_path)
    first = files()
    assert json.loads(first["metrics.json"])["status"] == "ok"

    p = run_cli(base, tmp_path, check=False)  # the same command again: refused, nothing touched
    assert p.returncode != 0 and "already holds a finished run" in p.stderr and "existing_run=rerun" in p.stderr
    assert files() == first

    p = run_cli([*base, "existing_run=rerun", "seed=abc"], tmp_path, check=False)  # fails its checks
    assert p.returncode != 0 and "seed='abc': must be an integer" in p.stderr
    assert files() == first

    run_cli([*base, "existing_run=rerun"], tmp_path)
    second = files()
    assert json.loads(second["metrics.json"])["previous_run"] == "previous-1"
    assert second["metrics.previous-1.json"] == first["metrics.json"]
    for name, data in first.items():
        if name.startswith("checkpoints/"):
            assert second[name.replace("checkpoints/", "checkpoints.previous-1/")] == data

    run_cli([*base, "existing_run=rerun"], tmp_path)  # a second re-run: generation 2, generation 1 as it was
    third = files()
    assert third["metrics.previous-2.json"] == second["metrics.json"]
    assert {k: v for k, v in third.items() if "previous-1" in k} == {k: v for k, v in second.items() if "previous-1" in k}

    run_cli([*base, "existing_run=continue", "trainer.max_steps=6", "trainer.max_epochs=3"], tmp_path)
    assert json.loads((run / "metrics.json").read_text())["global_step"] == 6  # went on from step 4
    assert {k: v for k, v in files().items() if "previous" in k} == {k: v for k, v in third.items() if "previous" in k}
