"""A sweep's records kept beside its docs page: the page rebuilt from them, the sweep continued from them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from helpers import run_cli, write_run
from lara.analysis.findings import judge_sweep
from lara.analysis.report import summarise, write_report
from lara.analysis.run_archive import RESTORED_KEY, archive_dir, restore_runs
from lara.analysis.runs import load_runs
from lara.training import resume

CONFIG = {"seed": 0, "optim.lr": 0.001, "input_emb._target_": "lara.embeddings.input.CameraRays"}


@pytest.fixture
def no_sweep_files(tmp_path, monkeypatch):
    # The hand-made sweep borrows no real sweep name, but keep the repo's files out all the same.
    sweeps = tmp_path / "sweeps"
    sweeps.mkdir()
    monkeypatch.setattr("lara.analysis.report.SWEEPS_DIR", sweeps)
    return sweeps


def set_fields(run_dir: Path, **fields) -> None:
    data = json.loads((run_dir / "metrics.json").read_text())
    (run_dir / "metrics.json").write_text(json.dumps({**data, **fields}))


@pytest.fixture
def sweep(tmp_path):
    """multirun/emb: rays and fourier on two seeds (with learning curves), a failed point and one
    killed mid-schedule (status running, with a checkpoint the archive cannot hold)."""
    root = tmp_path / "multirun" / "emb"
    for value, ious in {"rays": [0.30, 0.34], "fourier": [0.02, 0.01]}.items():
        for seed, iou in enumerate(ious):
            run = write_run(root, [f"input_emb={value}", f"seed={seed}"], iou, sweep_name="emb")
            set_fields(run, config={**CONFIG, "seed": seed}, commit="a" * 40, wall_time_s=600.0)
            (run / "metrics.csv").write_text(f"step,val/iou\n500,0.0\n1000,{iou}\n")
    failed = write_run(root, ["input_emb=petr", "seed=0"], None, status="failed", sweep_name="emb", error="RuntimeError: x")
    set_fields(failed, commit="a" * 40)
    write_run(root, ["input_emb=petr", "seed=1"], None, status="running", sweep_name="emb")
    return root


def table(root: Path) -> list[tuple[str, list[float], int]]:
    return [(r.label, r.values, r.n_failed) for r in summarise(load_runs(root), name="emb").rows]


def test_the_docs_records_rebuild_the_page_table(sweep, tmp_path, no_sweep_files):
    docs = tmp_path / "docs"
    result = write_report(sweep, tmp_path / "out", docs_dir=docs)
    archive = archive_dir(docs, "emb")
    assert archive == docs / "runs" / "emb"
    assert sorted(p.relative_to(archive).as_posix() for p in archive.rglob("*.*")) == [
        "input_emb=fourier,seed=0/metrics.csv", "input_emb=fourier,seed=0/metrics.json",
        "input_emb=fourier,seed=1/metrics.csv", "input_emb=fourier,seed=1/metrics.json",
        "input_emb=petr,seed=0/metrics.json",  # failed: listed on the rebuilt page too
        "input_emb=rays,seed=0/metrics.csv", "input_emb=rays,seed=0/metrics.json",
        "input_emb=rays,seed=1/metrics.csv", "input_emb=rays,seed=1/metrics.json",
    ]  # the running point is not archived: it continues from its checkpoint
    assert len(result["archived"]) == 5
    assert table(archive) == [row for row in table(sweep) if row[0] != "petr"] + [("petr", [], 1)]
    assert "- Records: `" + str(archive) + "` (`python src/report.py " in result["docs_page"].read_text()
    # A report made from the archive itself, with --docs, leaves its records as they were.
    before = {p: p.read_bytes() for p in archive.rglob("*.*")}
    write_report(archive, tmp_path / "out2", docs_dir=docs)
    assert {p: p.read_bytes() for p in archive.rglob("*.*")} == before


def test_restored_records_are_finished_points_and_the_page_says_where_they_came_from(sweep, tmp_path, no_sweep_files):
    docs = tmp_path / "docs"
    write_report(sweep, tmp_path / "out", docs_dir=docs)
    other = tmp_path / "elsewhere" / "emb"  # another machine: one point already trained there
    live = write_run(other, ["input_emb=rays", "seed=0"], 0.25, sweep_name="emb")
    set_fields(live, config=CONFIG, commit="b" * 40)
    live_bytes = (live / "metrics.json").read_bytes()
    restored, kept = restore_runs(archive_dir(docs, "emb"), other)
    assert kept == [live] and (live / "metrics.json").read_bytes() == live_bytes  # never replaced
    assert len(restored) == 4 and (other / "input_emb=rays,seed=1" / "metrics.csv").is_file()
    record = json.loads((other / "input_emb=rays,seed=1" / "metrics.json").read_text())
    assert record[RESTORED_KEY] == str(archive_dir(docs, "emb")) and record["best"]["val/iou"] == 0.34
    # A re-launch of the sweep skips a restored point of the same config, and trains one whose config changed.
    point = other / "input_emb=rays,seed=1"
    state = resume.RunDirState.read(point)
    same = resume.decide(state, {**CONFIG, "seed": 1}, multirun=True, resume_finished=True,
                         existing_run="refuse", ckpt_path=None, run_dir=point)
    assert same.action == "skip"
    changed = resume.decide(state, {**CONFIG, "seed": 1, "optim.lr": 0.002}, multirun=True, resume_finished=True,
                            existing_run="refuse", ckpt_path=None, run_dir=point)
    assert changed.action == "run" and changed.previous == "keep" and "optim.lr" in changed.reason
    page = write_report(other, tmp_path / "out3", docs_dir=tmp_path / "docs2")["docs_page"].read_text()
    assert (f"- Runs: 4 of the runs restored from `{archive_dir(docs, 'emb')}` (trained at commit `{'a' * 40}`), "
            "1 trained in this dir") in page
    # Archived again, a restored record is the archive's own, without the restore marker.
    again = json.loads((archive_dir(tmp_path / "docs2", "emb") / "input_emb=rays,seed=1" / "metrics.json").read_text())
    assert RESTORED_KEY not in again and again["commit"] == "a" * 40


def test_a_row_whose_seeds_ran_other_configs_gets_no_verdict(sweep, tmp_path):
    sweeps = tmp_path / "sweeps"
    (sweeps / "findings").mkdir(parents=True)
    (sweeps / "emb.yaml").write_text("hydra:\n  sweeper:\n    params:\n      input_emb: rays,fourier\n      seed: 0,1\n")
    (sweeps / "findings" / "emb.yaml").write_text("findings:\n  - above: [rays, fourier]\n")
    assert judge_sweep(load_runs(sweep), "emb", sweeps, metric="best.val/iou").verdicts[0].comparison.test is not None
    # Seed 1 of rays restored from a checkout whose default learning rate was another.
    set_fields(sweep / "input_emb=rays,seed=1", config={**CONFIG, "seed": 1, "optim.lr": 0.002})
    verdict, = judge_sweep(load_runs(sweep), "emb", sweeps, metric="best.val/iou").verdicts
    assert verdict.verdict == "undecided"
    assert verdict.reason == ("row rays: its runs differ in config optim.lr: 0.001 -> 0.002, not only in the seed")


def test_a_damaged_archive_is_named_and_nothing_is_restored(sweep, tmp_path, no_sweep_files):
    docs = tmp_path / "docs"
    write_report(sweep, tmp_path / "out", docs_dir=docs)
    damaged = archive_dir(docs, "emb") / "input_emb=rays,seed=1" / "metrics.json"
    damaged.write_text('{"status": "ok", "best": ')
    target = tmp_path / "new" / "emb"
    with pytest.raises(ValueError, match=str(damaged)):
        restore_runs(archive_dir(docs, "emb"), target)
    assert not target.exists()
    with pytest.raises(ValueError, match="holds no metrics.json: not a run archive"):
        restore_runs(tmp_path / "out", target)


def test_cli_restores_then_reports(sweep, tmp_path):
    docs = tmp_path / "docs"
    run_cli([str(sweep), "--docs", str(docs)], tmp_path, script="report.py")
    target = tmp_path / "again" / "emb"
    proc = run_cli([str(target), "--restore", str(archive_dir(docs, "emb"))], tmp_path, script="report.py")
    assert f"restored 5 runs from {archive_dir(docs, 'emb')} into {target}" in proc.stdout
    assert "| rays |" in proc.stdout and (target / "report.md").is_file()
    refused = run_cli([str(target), "--restore", str(tmp_path / "nowhere")], tmp_path, script="report.py", check=False)
    assert refused.returncode != 0 and f"archive dir {tmp_path / 'nowhere'} does not exist" in refused.stderr
