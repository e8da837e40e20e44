"""Learning curves from the runs' CSV logs: mean over seeds per setting."""

import json

from lara.analysis.curves import curves_markdown, plot_curves, sweep_curves


def fake_run(root, name, overrides, rows, status="ok"):
    d = root / name
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({"status": status, "overrides": overrides}))
    lines = ["epoch,step,train/loss,val/iou,val/prob_gap"]
    lines += [f"0,{s},0.5,," for s, _ in rows]  # training rows carry no val metrics
    lines += [f"0,{s},,{iou},{iou / 2}" for s, iou in rows]
    (d / "metrics.csv").write_text("\n".join(lines) + "\n")


def test_curves_average_seeds_per_setting_and_plot(tmp_path):
    fake_run(tmp_path, "a0", ["trainability=paper", "seed=0"], [(100, 0.0), (200, 0.1)])
    fake_run(tmp_path, "a1", ["trainability=paper", "seed=1"], [(100, 0.2), (200, 0.3)])
    fake_run(tmp_path, "b0", ["trainability=all", "seed=0"], [(100, 0.4), (200, 0.5)])
    curves = sweep_curves(tmp_path, "val/iou")
    assert set(curves) == {"trainability=paper", "trainability=all"}
    assert curves["trainability=paper"][200] == [0.1, 0.3]
    assert curves["trainability=all"][100] == [0.4]
    png = plot_curves(tmp_path, tmp_path / "curves.png")
    assert png.is_file() and png.stat().st_size > 1000


def test_no_csv_logs_gives_no_plot(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps({"status": "ok", "overrides": ["seed=0"]}))
    assert plot_curves(tmp_path, tmp_path / "curves.png") is None


def test_curves_as_tables_mean_over_seeds_per_validation(tmp_path):
    fake_run(tmp_path, "a0", ["trainability=paper", "seed=0"], [(99, 0.0), (199, 0.1)])
    fake_run(tmp_path, "a1", ["trainability=paper", "seed=1"], [(99, 0.2), (199, 0.3)])
    fake_run(tmp_path, "b0", ["trainability=all", "seed=0"], [(199, 0.5)])
    md = curves_markdown(tmp_path)
    iou, gap = md.split("`val/prob_gap`")
    assert "| setting | 100 | 200 |" in iou  # logged at global step - 1
    assert "| trainability=paper (n=2) | 0.100 | 0.200 |" in iou
    assert "| trainability=all (n=1) | — | 0.500 |" in iou
    assert "| trainability=paper (n=2) | 0.050 | 0.100 |" in gap


def test_no_csv_logs_gives_no_curve_tables(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps({"status": "ok", "overrides": ["seed=0"]}))
    assert curves_markdown(tmp_path) == ""


def test_curves_follow_the_report_row_order(tmp_path):
    # As strings "128" < "256" < "32"; the report orders numbers ascending and so must the curves.
    for n in (128, 256, 32):
        fake_run(tmp_path, f"n{n}", [f"latents.N={n}", "seed=0"], [(99, n / 1000)])
    assert list(sweep_curves(tmp_path, "val/iou")) == ["latents.N=32", "latents.N=128", "latents.N=256"]
    rows = [line.split(" ")[1] for line in curves_markdown(tmp_path).splitlines() if line.startswith("| latents.N=")]
    assert rows == ["latents.N=32", "latents.N=128", "latents.N=256"] * 2  # val/iou table, then prob_gap


def test_curves_are_over_the_finished_runs_the_table_counts(tmp_path):
    """A point still running (or killed, or failed) would add a seed to the early steps only."""
    fake_run(tmp_path, "a0", ["trainability=paper", "seed=0"], [(99, 0.0), (199, 0.1)])
    fake_run(tmp_path, "a1", ["trainability=paper", "seed=1"], [(99, 0.6)], status="running")
    fake_run(tmp_path, "a2", ["trainability=paper", "seed=2"], [(99, 0.8)], status="failed")
    fake_run(tmp_path, "b0", ["trainability=all", "seed=0"], [(99, 0.4)])
    assert sweep_curves(tmp_path, "val/iou")["trainability=paper"] == {99: [0.0], 199: [0.1]}
    assert "| trainability=paper (n=1) | 0.000 | 0.100 |" in curves_markdown(tmp_path)
