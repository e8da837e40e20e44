"""Sweep reports from synthetic metrics.json trees (the end-to-end sweep tests are in test_sweeps.py)."""

import csv
import json
import re
import shutil
from pathlib import Path

import pytest

from helpers import REPO, run_cli, write_run
from lara.analysis.paper import PAPER_IOU
from lara.analysis.report import is_numeric, summarise, to_markdown, to_mermaid, write_report
from lara.analysis.runs import load_runs, parse_overrides, swept_keys
from lara.records import is_result_neutral


@pytest.fixture(autouse=True)
def no_sweep_files(tmp_path, monkeypatch):
    """The synthetic sweeps borrow real sweep names; keep the repo's sweep files (whose grids
    would add not-started points) out of these reports unless a test writes its own."""
    sweeps = tmp_path / "sweeps"
    sweeps.mkdir()
    monkeypatch.setattr("lara.analysis.report.SWEEPS_DIR", sweeps)
    return sweeps


@pytest.fixture
def embedding_sweep(tmp_path):
    root = tmp_path / "multirun" / "input_embeddings"
    write_run(root, ["input_emb=rays", "seed=0"], 0.30)
    write_run(root, ["input_emb=rays", "seed=1"], 0.34, steps=2310)  # stopped early by max_minutes
    write_run(root, ["input_emb=fourier", "seed=0"], 0.20)
    write_run(root, ["input_emb=fourier", "seed=1"], None, status="failed",
              error="RuntimeError: fail_for_test\nTraceback ...")
    # A job killed before writing metrics.json: only Hydra's .hydra dir exists.
    killed = root / "input_emb=petr,seed=0" / ".hydra"
    killed.mkdir(parents=True)
    (killed / "overrides.yaml").write_text("- input_emb=petr\n- seed=0\n")
    return root


def test_parse_overrides_drops_hydra_prefixes():
    assert parse_overrides(["latents.N=64", "+extra=a=b", "++x=1"]) == {"latents.N": "64", "extra": "a=b", "x": "1"}
    with pytest.raises(ValueError, match="noequals"):
        parse_overrides(["noequals"])


def test_seed_is_not_a_swept_key(embedding_sweep):
    runs = load_runs(embedding_sweep)
    assert len(runs) == 5
    assert swept_keys(runs) == ["input_emb"]


def test_keys_kept_out_of_dir_names_are_not_factors(tmp_path):
    from omegaconf import OmegaConf

    train_cfg = OmegaConf.load(REPO / "conf" / "train.yaml")
    assert all(is_result_neutral(k) for k in train_cfg.hydra.job.config.override_dirname.exclude_keys)
    # One point re-run with another logger and resume_finished=false: still one factor.
    write_run(tmp_path, ["input_emb=rays", "seed=0", "logger=csv"], 0.3)
    write_run(tmp_path, ["input_emb=petr", "seed=0", "logger=none", "resume_finished=false"], 0.2)
    assert swept_keys(load_runs(tmp_path)) == ["input_emb"]


def test_rows_average_over_seeds_and_count_failures(embedding_sweep):
    summary = summarise(load_runs(embedding_sweep), name="input_embeddings")
    rows = {r.label: r for r in summary.rows}
    # Paper table order: rays, ..., fourier, petr.
    assert [r.label for r in summary.rows] == ["rays", "fourier", "petr"]
    assert rows["rays"].mean == pytest.approx(32.0)
    assert rows["rays"].std == pytest.approx(2.8284, abs=1e-3)  # sample std of 30, 34
    assert rows["rays"].n_ok == 2 and rows["rays"].paper == PAPER_IOU[("input_emb", "rays")] == 35.4
    assert rows["fourier"].n_ok == 1 and rows["fourier"].n_failed == 1
    assert rows["petr"].n_ok == 0 and rows["petr"].n_missing == 1
    assert [r.overrides["input_emb"] for r in summary.failed] == ["fourier"]


def test_markdown_shows_ours_beside_the_paper_and_lists_failures(embedding_sweep):
    text = to_markdown(summarise(load_runs(embedding_sweep), name="input_embeddings"))
    assert "| rays | 32.0 ± 2.8 | 34.0 ± 2.8 | 2 | 2,310–2,500 | 0 | 0 | 35.4 |" in text
    assert "| fourier | 20.0 | 22.0 | 1 | 2,500 | 1 | 0 | 30.5 |" in text
    assert "| petr | — | — | 0 | — | 0 | 1 | 34.8 |" in text
    assert "`input_emb=fourier seed=1`: RuntimeError: fail_for_test" in text


def test_mermaid_chart_plots_the_means_beside_the_paper(embedding_sweep, tmp_path):
    summary = summarise(load_runs(embedding_sweep), name="input_embeddings")
    chart = to_mermaid(summary).splitlines()
    assert chart[:2] == ["```mermaid", "xychart-beta"] and chart[-1] == "```"
    # petr has no finished run, so it has no bar; the paper line follows the same rows.
    assert '    x-axis "input_emb" ["rays", "fourier"]' in chart
    assert "    bar [32.0, 20.0]" in chart and "    line [35.4, 30.5]" in chart
    assert "    y-axis \"best.val/iou (%)\" 0 --> 40" in chart
    assert "```mermaid" in write_report(embedding_sweep, tmp_path / "r")["markdown"].read_text()


def test_mermaid_chart_of_a_numeric_key_is_a_line_without_paper(tmp_path):
    for n, iou in [(128, 0.2), (32, 0.1)]:
        write_run(tmp_path, [f"latents.N={n}", "seed=0"], iou, sweep_name="sensitivity_N")
    chart = to_mermaid(summarise(load_runs(tmp_path), name="sensitivity_N"))
    assert '"latents.N" ["32", "128"]' in chart and "    line [10.0, 20.0]" in chart
    assert "bar [" not in chart and chart.count("line [") == 1  # Fig. 3 has no numbers to draw


def test_runs_stopped_at_different_steps_get_a_step_matched_table(tmp_path):
    # Validations every 500 steps; the cap stopped the costlier embedding at step 2,343.
    curves = {("rays", 0): {500: 0.0, 1000: 0.1, 1500: 0.3, 2000: 0.2, 2343: 0.25},
              ("rays", 1): {500: 0.0, 1000: 0.2, 1500: 0.2, 2000: 0.4, 2500: 0.5},
              ("petr", 0): {500: 0.1, 1000: 0.1, 1500: 0.1, 2000: 0.1, 2500: 0.6}}
    for (emb, seed), curve in curves.items():
        run = write_run(tmp_path, [f"input_emb={emb}", f"seed={seed}"], max(curve.values()), steps=max(curve))
        rows = ["epoch,step,train/loss,val/iou"] + [f"0,{s},0.5," for s in curve]
        rows += [f"0,{s},,{v}" for s, v in curve.items()]
        (run / "metrics.csv").write_text("\n".join(rows) + "\n")
    text = write_report(tmp_path)["markdown"].read_text()
    assert "best `val/iou` up to step 2,000" in text
    assert "| rays | 35.0 ± 7.1 | 2 |" in text  # best up to 2,000: 0.3 and 0.4
    assert "| petr | 10.0 | 1 |" in text


def test_write_report_creates_markdown_csv_and_png(embedding_sweep, tmp_path):
    out = write_report(embedding_sweep, tmp_path / "report")
    assert out["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with out["csv"].open() as f:
        rows = list(csv.DictReader(f))
    assert [r["input_emb"] for r in rows] == ["rays", "fourier", "petr"]
    assert float(rows[0]["iou_mean"]) == pytest.approx(32.0)
    assert rows[1]["failed"] == "1" and rows[0]["paper_iou"] == "35.4"
    assert (rows[0]["steps_min"], rows[0]["steps_max"], rows[2]["steps_min"]) == ("2310", "2500", "")
    assert out["summary"].name == "input_embeddings"  # from metrics.json sweep_name


def test_numeric_key_sorts_numerically_and_plots_a_curve(tmp_path):
    root = tmp_path / "sensitivity_N"
    for n, iou in [(512, 0.4), (64, 0.3), (128, 0.35)]:
        for seed in (0, 1):
            write_run(root, [f"latents.N={n}", f"seed={seed}"], iou + 0.01 * seed, sweep_name="sensitivity_N")
    out = write_report(root)
    summary = out["summary"]
    assert is_numeric(summary)
    assert [r.label for r in summary.rows] == ["64", "128", "512"]
    assert "IoU rises with N" in out["markdown"].read_text()
    assert (root / "report.png").exists()


def test_run_with_ok_status_but_no_metric_is_an_error(tmp_path):
    write_run(tmp_path, ["input_emb=rays", "seed=0"], None, status="ok")
    with pytest.raises(ValueError, match="best.val/iou"):
        summarise(load_runs(tmp_path))


def test_a_damaged_record_is_named_and_the_rest_reported(embedding_sweep, tmp_path):
    bad = embedding_sweep / "input_emb=rays,seed=0" / "metrics.json"
    bad.write_text("[1, 2]")  # valid JSON, not a record; no .hydra dir says which point it was
    out = write_report(embedding_sweep, tmp_path / "out")
    rows = {r.label: r for r in out["summary"].rows}
    assert list(rows) == ["rays", "fourier", "petr"] and rows["rays"].values == [34.0]
    text = out["markdown"].read_text()
    assert "5 runs in the sweep: 2 ok, 1 failed, 1 missing, 1 damaged." in text
    assert f"### Damaged records (left out: re-run their points, or mend the files)\n\n- {bad}: missing 'status' " \
           "or 'overrides' (keys: list)" in text


def test_empty_or_absent_dir_fails_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_runs(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="no runs found"):
        summarise(load_runs(tmp_path))


@pytest.mark.slow  # subprocess CLI run
def test_cli_writes_the_report(embedding_sweep, tmp_path, no_sweep_files):
    result = run_cli([str(embedding_sweep), "--out", str(tmp_path / "cli"), "--sweeps-dir", str(no_sweep_files)],
                     tmp_path, script="report.py")
    assert "| rays | 32.0 ± 2.8" in result.stdout
    assert {p.name for p in (tmp_path / "cli").iterdir()} == {"report.md", "report.csv", "report.png"}
    twin = tmp_path / "twin"
    write_run(twin, ["input_emb=rays", "seed=0"], 0.18, sweep_name="input_embeddings_cpu")
    result = run_cli([str(embedding_sweep), "--out", str(tmp_path / "cli2"), "--beside", str(twin),
                      "--sweeps-dir", str(no_sweep_files)], tmp_path, script="report.py")
    assert "| rays | 32.0 ± 2.8 | 34.0 ± 2.8 | 2 | 2,310–2,500 | 0 | 0 | 18.0 | 1 | 35.4 |" in result.stdout
    # The repo's sweeps/input_embeddings.yaml (the default) plans points this sweep never started.
    result = run_cli([str(embedding_sweep), "--out", str(tmp_path / "cli3")], tmp_path, script="report.py")
    assert "(not started)" in result.stdout


def test_capped_runs_stay_out_of_the_means_unless_asked(tmp_path):
    write_run(tmp_path, ["input_emb=rays", "seed=0"], 0.30)
    write_run(tmp_path, ["input_emb=rays", "seed=1"], 0.10, status="capped", steps=1535)
    write_run(tmp_path, ["input_emb=fourier", "seed=0"], 0.20)
    runs = load_runs(tmp_path)
    left_out = {r.label: r for r in summarise(runs).rows}
    assert left_out["rays"].values == [30.0] and left_out["rays"].n_missing == 0
    text = to_markdown(summarise(runs))
    assert "1 capped run(s) are left out of the means" in text and "stopped at step 1,535" in text
    included = {r.label: r for r in summarise(runs, include_capped=True).rows}
    assert included["rays"].values == [30.0, 10.0] and included["rays"].steps == [2500, 1535]
    assert "are in the means above" in to_markdown(summarise(runs, include_capped=True))


def test_docs_page_says_how_and_where_the_table_was_made(embedding_sweep, tmp_path):
    import datetime as dt

    from lara.analysis.docs_page import write_docs_page
    from lara.analysis.runs import load_runs

    # every point ran with logger=csv and took 2 min; three recorded when: two side by side
    # (00:00-00:02, 00:01-00:03), one in another session (05:00-05:02), so the machine was busy 5 min
    spans = [("00:00", "00:02"), ("00:01", "00:03"), ("05:00", "05:02"), (None, None)]
    for run, (start, end) in zip(sorted(embedding_sweep.rglob("metrics.json")), spans, strict=True):
        data = json.loads(run.read_text())
        data["overrides"] = [*data["overrides"], "logger=csv"]
        data["wall_time_s"] = 120.0
        if start:
            data["started_at"], data["ended_at"] = f"2026-12-24T{start}:00+00:00", f"2026-12-24T{end}:00+00:00"
        run.write_text(json.dumps(data))
    result = write_report(embedding_sweep, tmp_path / "out", docs_dir=tmp_path / "docs")
    page = result["docs_page"]
    assert page == tmp_path / "docs" / "input_embeddings.md"
    text = page.read_text()
    assert "- Command: `python src/train.py -m sweep=input_embeddings logger=csv`" in text
    assert "- Wall time: 8 min summed over 4 runs (2.0-2.0 min each); the 3 runs that recorded when they ran " \
           "kept the machine busy 5 min (runs side by side counted once)" in text
    # a point still running: its partial time is left out of both figures, and the page says so
    running = sorted(embedding_sweep.rglob("metrics.json"))[2]
    running.write_text(json.dumps({**json.loads(running.read_text()), "status": "running", "ended_at": None}))
    text = write_report(embedding_sweep, tmp_path / "out", docs_dir=tmp_path / "docs")["docs_page"].read_text()
    assert "- Wall time: 6 min summed over 3 runs (2.0-2.0 min each); 1 recorded as running (or killed) not " \
           "counted; the 2 runs that recorded when they ran kept the machine busy 3 min" in text
    assert re.search(r"- Commit: `[0-9a-f]{40}", text) and "- Machine: " in text and " cores" in text
    report = (tmp_path / "out" / "report.md").read_text()
    assert text.endswith("not this page.\n\n" + report.lstrip("\n"))  # the report itself, after a blank line
    dated = write_docs_page(tmp_path / "d2", "x", load_runs(embedding_sweep), "", embedding_sweep,
                            today=dt.date(2026, 12, 15))
    assert "- Date: 2026-12-15" in dated.read_text()


def test_another_sweep_of_the_same_grid_stands_beside_ours(embedding_sweep, tmp_path):
    """--beside: the azimuth-bias twin's column beside the geometry-free sweep's, matched by setting."""
    twin = tmp_path / "multirun" / "input_embeddings_cpu"
    write_run(twin, ["input_emb=rays", "seed=0", "logger=csv"], 0.18, sweep_name="input_embeddings_cpu")
    write_run(twin, ["input_emb=rays", "seed=1", "logger=csv"], 0.20, sweep_name="input_embeddings_cpu")
    write_run(twin, ["input_emb=fourier", "seed=0", "logger=csv"], 0.22, sweep_name="input_embeddings_cpu")
    for run in twin.rglob("metrics.json"):
        data = json.loads(run.read_text())
        run.write_text(json.dumps({**data, "wall_time_s": 600.0}))
    out = write_report(embedding_sweep, tmp_path / "out", docs_dir=tmp_path / "docs", beside=[twin])
    text = out["markdown"].read_text()
    assert "| input_emb | IoU (ours) | IoU vis>40% (ours) | runs | steps | failed | missing " \
           "| IoU (input_embeddings_cpu) | runs (input_embeddings_cpu) | paper (nuScenes) |" in text
    assert "| rays | 32.0 ± 2.8 | 34.0 ± 2.8 | 2 | 2,310–2,500 | 0 | 0 | 19.0 ± 1.4 | 2 | 35.4 |" in text
    assert "| fourier | 20.0 | 22.0 | 1 | 2,500 | 1 | 0 | 22.0 | 1 | 30.5 |" in text
    assert "| petr | — | — | 0 | — | 0 | 1 | — | 0 | 34.8 |" in text  # the twin has no petr
    # The chart's second bar series is the twin's, in our row order (rays, fourier).
    assert "    bar [32.0, 20.0]" in text and "    bar [19.0, 22.0]" in text
    with out["csv"].open() as f:
        rows = {r["input_emb"]: r for r in csv.DictReader(f)}
    assert float(rows["rays"]["input_embeddings_cpu_iou_mean"]) == pytest.approx(19.0)
    assert rows["petr"]["input_embeddings_cpu_runs"] == "0" and rows["petr"]["input_embeddings_cpu_iou_mean"] == ""
    assert out["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = out["docs_page"].read_text()
    assert f"--docs {tmp_path / 'docs'} --beside {twin}`" in page
    assert "- Beside it, `input_embeddings_cpu`: `python src/train.py -m sweep=input_embeddings_cpu logger=csv`; " \
           "wall time 30 min summed over 3 runs (10.0-10.0 min each); the runs did not record when they ran" in page


def test_a_sweep_of_another_grid_cannot_stand_beside(embedding_sweep, tmp_path):
    other = tmp_path / "sensitivity_N"
    for n in (64, 128):
        write_run(other, [f"latents.N={n}", "seed=0"], 0.3, sweep_name="sensitivity_N")
    with pytest.raises(ValueError, match=r"sensitivity_N sweeps \['latents.N'\], runs without \['input_emb'\]; "
                                         r"input_embeddings sweeps \['input_emb'\]"):
        write_report(embedding_sweep, tmp_path / "out", beside=[other])
    with pytest.raises(ValueError, match="is the sweep input_embeddings itself"):
        write_report(embedding_sweep, tmp_path / "out", beside=[embedding_sweep])
    with pytest.raises(FileNotFoundError, match="nowhere"):
        write_report(embedding_sweep, tmp_path / "out", beside=[tmp_path / "nowhere"])


def test_a_numeric_sweep_beside_another_plots_two_curves(tmp_path):
    ours, twin = tmp_path / "sensitivity_N_geometry_free_cpu", tmp_path / "sensitivity_N_cpu"
    for root, base in ((ours, 0.1), (twin, 0.2)):
        for n in (32, 128, 256):
            write_run(root, [f"latents.N={n}", "seed=0"], base + n / 1000, sweep_name=root.name)
    out = write_report(ours, beside=[twin])
    text = out["markdown"].read_text()
    assert "    line [13.2, 22.8, 35.6]" in text and "line = ours, sensitivity_N_cpu" in text
    assert out["plot"].exists()


def test_a_study_page_sums_its_evaluations_and_names_the_checkpoints(embedding_sweep, tmp_path):
    from lara.analysis.docs_page import write_study_page

    entries = [{"wall_time_s": 60.0}, {"wall_time_s": 30.0}, {"status": "ok"}]  # the last from before timing
    page = write_study_page(tmp_path / "docs", embedding_sweep, "rig_transfer", "rig_transfer.py",
                            [f"sweep_dir={embedding_sweep}", "docs_dir=docs"], entries, "| table |\n")
    text = page.read_text()
    assert page.name == "input_embeddings_rig_transfer.md" and text.startswith("# input_embeddings: rig transfer\n")
    assert f"- Command: `python src/rig_transfer.py sweep_dir={embedding_sweep} docs_dir=docs`" in text
    assert "- Wall time: 1.5 min summed over 2 evaluations; 1 evaluation(s) made before times were recorded" in text
    assert "- The checkpoints: `python src/train.py -m sweep=input_embeddings`" in text
    assert re.search(r"- Commit: `[0-9a-f]{40}", text) and text.endswith("| table |\n")


def test_the_commit_line_counts_code_changes_not_docs_changes(tmp_path):
    import subprocess

    from lara.analysis.docs_page import git_commit

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("old\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_commit(tmp_path)
    assert re.fullmatch(r"[0-9a-f]{40}", clean)
    (tmp_path / "docs" / "page.md").write_text("a page just written\n")
    assert git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path) == f"{clean} + uncommitted changes"


def test_points_of_the_sweep_file_that_never_started_count_as_missing(tmp_path, no_sweep_files):
    (no_sweep_files / "sensitivity_N.yaml").write_text(
        "hydra:\n  sweeper:\n    params:\n      seed: 0,1\n      latents.N: 32,128,256\n")
    root = tmp_path / "multirun" / "sensitivity_N"
    # Launched as two streams on part of the grid; the N = 256 stream never started.
    for n, seed, iou in (("32", "0", 0.2), ("32", "1", 0.3), ("128", "0", 0.4)):
        write_run(root, ["sweep=sensitivity_N", f"seed={seed}", f"latents.N={n}", "logger=csv"], iou,
                  sweep_name="sensitivity_N")
    out = write_report(root)
    summary = out["summary"]
    assert summary.keys == ["latents.N"]  # the shared sweep= and logger= overrides are no factor
    assert [(r.label, r.n_ok, r.n_missing) for r in summary.rows] == [("32", 2, 0), ("128", 1, 1), ("256", 0, 2)]
    text = out["markdown"].read_text()
    assert "- `sweep=sensitivity_N logger=csv seed=1 latents.N=128` (not started)" in text
    assert "| 256 | — |" in text and text.count("(not started)") == 3
    assert "6 runs in the sweep: 3 ok, 3 missing." in text  # the total counts the planned points
    # A launch with values of its own (N = 16) ran another grid: the file's points are not its.
    extra = write_run(root, ["sweep=sensitivity_N", "seed=0", "latents.N=16", "logger=csv"], 0.1,
                      sweep_name="sensitivity_N")
    assert [(r.label, r.n_missing) for r in write_report(root)["summary"].rows] == [("16", 0), ("32", 0), ("128", 0)]
    shutil.rmtree(extra)
    # Without the sweep file nothing can know the N = 256 points were planned.
    (no_sweep_files / "sensitivity_N.yaml").unlink()
    assert [r.label for r in write_report(root)["summary"].rows] == ["32", "128"]


def test_a_renamed_sweep_page_names_the_sweep_file_it_ran(tmp_path, no_sweep_files):
    root = tmp_path / "multirun" / "search_more"
    for seed, iou in (("0", 0.2), ("1", 0.3)):
        write_run(root, ["sweep=search", "sweep_name=search_more", "logger=csv", f"seed={seed}"], iou,
                  sweep_name="search_more")
    out = write_report(root, docs_dir=tmp_path / "docs")
    text = out["docs_page"].read_text()
    # There is no sweeps/search_more.yaml: the command must run the file the runs named.
    assert "- Command: `python src/train.py -m sweep=search logger=csv sweep_name=search_more`" in text
