"""A sweep point that another sweep already trained is copied, not trained again (reuse_runs_from):
only a finished run of exactly its result config, with its curves and checkpoints, named as copied;
a sweep page does not count its time."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from helpers import compose_train, run_cli
from lara.analysis.docs_page import wall_time
from lara.analysis.run_archive import provenance
from lara.analysis.runs import load_runs
from lara.config_checks import ConfigError, validate_config
from lara.records import RESTORED_KEY, SHARED_KEY, RunRecord
from lara.training.shared_runs import copy_run, find_same_run

CONFIG = {"seed": 0, "optim.lr": 1e-3, "latents.N": 128}


def write_record(run_dir: Path, status="ok", config=CONFIG, **fields) -> Path:
    run_dir.mkdir(parents=True)
    record = {"status": status, "overrides": [f"{k}={v}" for k, v in (config or {}).items()], "config": config,
              "best": {"val/iou": 0.24}, "wall_time_s": 600.0, "commit": "c" * 40, **fields}
    (run_dir / "metrics.json").write_text(json.dumps(record))
    return run_dir


def test_only_a_finished_run_of_the_same_config_is_found_in_the_order_given(tmp_path, caplog):
    a, b = tmp_path / "a", tmp_path / "b"
    write_record(a / "p1", status="running")  # not finished
    write_record(a / "p2", status="capped")  # stopped by the clock: not its schedule
    write_record(a / "p3", config={**CONFIG, "seed": 1})  # another seed
    write_record(a / "p4", config={**CONFIG, "latents.N": 64})  # another model
    write_record(a / "p5", config=None)  # config not recorded: cannot be checked
    (a / "p6").mkdir()
    (a / "p6" / "metrics.json").write_text('{"status": "ok", "overr')  # cut short
    write_record(b / "same")
    write_record(tmp_path / "c" / "same")
    with caplog.at_level(logging.WARNING):
        found = find_same_run([tmp_path / "missing", a, b, tmp_path / "c"], dict(CONFIG))
    assert found is not None and found[0] == b / "same" and found[1].metric("best.val/iou") == 0.24
    assert "p6" in caplog.text and "cannot be read" in caplog.text
    assert find_same_run([a], dict(CONFIG)) is None
    assert find_same_run([b], dict(CONFIG), exclude=b / "same") is None  # the point's own dir
    # A key added since the source ran, null when off, is no difference (lara.records.config_changes).
    assert find_same_run([b], {**CONFIG, "latents.logit_scale": None}) is not None


def test_the_copy_takes_this_points_name_and_keeps_where_and_when_it_was_trained(tmp_path):
    source = write_record(tmp_path / "emb" / "input_emb=rays,seed=0", sweep_name="emb",
                          started_at="2026-12-24T01:00:00+00:00", ended_at="2026-12-24T01:20:00+00:00",
                          **{RESTORED_KEY: "docs/results/runs/emb"})
    (source / "metrics.csv").write_text("step,val/iou\n500,0.1\n")
    (source / "checkpoints").mkdir()
    for name in ("best-epoch5-step3000.ckpt", "last.ckpt"):
        (source / "checkpoints" / name).write_bytes(b"weights " + name.encode())
    record = json.loads((source / "metrics.json").read_text())
    record.update(checkpoint_best=str(source / "checkpoints" / "best-epoch5-step3000.ckpt"),
                  checkpoint_last=str(source / "checkpoints" / "last.ckpt"))
    (source / "metrics.json").write_text(json.dumps(record))

    target = tmp_path / "query" / "query=coords_radial,seed=0"
    copied = copy_run(source, RunRecord.read(source / "metrics.json"), target,
                      overrides=["query=coords_radial", "seed=0"], sweep_name="query", choices={"query": "coords_radial"})
    on_disk = json.loads((target / "metrics.json").read_text())
    assert on_disk == copied.to_dict()
    assert on_disk["overrides"] == ["query=coords_radial", "seed=0"] and on_disk["sweep_name"] == "query"
    assert on_disk[SHARED_KEY] == str(source.resolve()) and RESTORED_KEY not in on_disk
    assert on_disk["output_dir"] == str(target.resolve())
    assert (on_disk["commit"], on_disk["started_at"], on_disk["config"]) == ("c" * 40, "2026-12-24T01:00:00+00:00", CONFIG)
    assert Path(on_disk["checkpoint_best"]).read_bytes() == b"weights best-epoch5-step3000.ckpt"
    assert Path(on_disk["checkpoint_best"]).parent == (target / "checkpoints").resolve()
    assert (target / "metrics.csv").read_text() == "step,val/iou\n500,0.1\n"
    assert (source / "checkpoints" / "last.ckpt").is_file()  # the source is left as it was


def test_a_page_names_the_copied_runs_and_does_not_count_their_time(tmp_path):
    sweep = tmp_path / "query"
    write_record(sweep / "query=coords,seed=0", sweep_name="query", wall_time_s=900.0)
    write_record(sweep / "query=coords_radial,seed=0", sweep_name="query", wall_time_s=600.0,
                 **{SHARED_KEY: str(tmp_path / "emb" / "input_emb=rays,seed=0")})
    runs = load_runs(sweep)
    assert wall_time(runs).startswith("15 min summed over 1 runs (15.0-15.0 min each); 1 runs copied from another sweep")
    assert provenance(runs) == ("1 copied from the identical runs of `emb` (`reuse_runs_from`: trained there, their "
                                "time counted there), 1 trained in this dir")


def test_reuse_runs_from_must_be_a_list_of_dirs():
    with pytest.raises(ConfigError, match=r"reuse_runs_from='multirun/emb': must be a list of dirs"):
        validate_config(compose_train(["experiment=tiny", "reuse_runs_from=multirun/emb"]))
    validate_config(compose_train(["experiment=tiny", "reuse_runs_from=[multirun/emb,docs/results/runs/emb]"]))


@pytest.mark.slow  # three tiny multirun sweeps in subprocesses, ~1 min
def test_a_sweep_copies_the_identical_point_of_another_and_trains_the_rest(tmp_path):
    first = run_cli(["-m", "experiment=tiny", "seed=0", f"hydra.sweep.dir={tmp_path / 'emb'}"], tmp_path)
    assert "not trained" not in first.stdout + first.stderr
    source = tmp_path / "emb" / "experiment=tiny,seed=0"
    trained = json.loads((source / "metrics.json").read_text())

    args = ["-m", "experiment=tiny", "seed=0,1", f"reuse_runs_from=[{tmp_path / 'missing'},{tmp_path / 'emb'}]",
            f"hydra.sweep.dir={tmp_path / 'query'}"]
    second = run_cli(args, tmp_path)
    out = second.stdout + second.stderr
    copied = json.loads((tmp_path / "query" / "experiment=tiny,seed=0" / "metrics.json").read_text())
    fresh = json.loads((tmp_path / "query" / "experiment=tiny,seed=1" / "metrics.json").read_text())
    assert copied[SHARED_KEY] == str(source.resolve()) and "not trained" in out and str(source) in out
    assert (copied["best"], copied["test"], copied["started_at"]) == (trained["best"], trained["test"], trained["started_at"])
    assert Path(copied["checkpoint_last"]).is_file() and Path(copied["checkpoint_last"]).parent.parent.name == "experiment=tiny,seed=0"
    assert fresh["status"] == "ok" and SHARED_KEY not in fresh  # seed 1: no run of its config anywhere

    # The sweep again: both points finished, skipped as any finished point (nothing copied again).
    before = (tmp_path / "query" / "experiment=tiny,seed=0" / "metrics.json").read_text()
    again = run_cli(args, tmp_path)
    assert "not trained" not in again.stdout + again.stderr and "skipping" in again.stdout + again.stderr
    assert (tmp_path / "query" / "experiment=tiny,seed=0" / "metrics.json").read_text() == before
