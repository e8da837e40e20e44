"""Learning curves of a sweep: val IoU and the probability gap against steps, mean over seeds.

Reads each run's `metrics.csv` (written with logger=csv); runs without one are left out.
The probability gap (mean predicted probability inside vehicles minus outside) rises before
IoU at threshold 0.5 does, so it shows learning that IoU cannot yet see.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from lara.analysis.runs import counted_statuses, load_runs, placed, setting_of, setting_sort_key, swept_keys

CURVE_METRICS = ("val/iou", "val/prob_gap")


def read_curve(csv_path: Path, metric: str) -> dict[int, float]:
    """{step: value} of one metric from a Lightning CSVLogger file (the last value per step)."""
    out = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            value = row.get(metric)
            if value not in (None, ""):
                out[int(row["step"])] = float(value)
    return out


def sweep_curves(root, metric: str) -> dict[str, dict[int, list[float]]]:
    """{setting label: {step: [value per seed]}} for the sweep under `root`, in the report's row
    order (numbers ascending: N = 32 before 128). The runs the table's means are over (status ok):
    a point still running would add seeds to the early steps only."""
    runs = [r for r in placed(load_runs(root)) if r.status in counted_statuses(False)
            and (r.path / "metrics.csv").is_file()]
    keys = swept_keys(runs)
    by_setting: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        for step, value in read_curve(run.path / "metrics.csv", metric).items():
            by_setting[setting_of(run, keys)][step].append(value)
    return {", ".join(f"{k}={v}" for k, v in setting) or "all runs": by_setting[setting]
            for setting in sorted(by_setting, key=setting_sort_key)}


def step_matched(root, metric: str = "val/iou") -> tuple[int, dict[tuple, list[float]]] | None:
    """Each finished run's best `metric` up to the last validation step that every run reached.

    A `max_minutes` cap stops runs at different steps (a costlier embedding gets fewer), so the
    report's main table compares equal wall-clock budgets; this compares step for step. Returns
    (that step, {setting: [value per seed]}), settings keyed as `report.summarise` keys its rows;
    None when runs lack CSV logs or share no validation step.
    """
    runs = [r for r in load_runs(root) if r.status == "ok"]
    if not runs or not all((r.path / "metrics.csv").is_file() for r in runs):
        return None
    curves = [read_curve(r.path / "metrics.csv", metric) for r in runs]
    common = set.intersection(*(set(c) for c in curves))
    if not common:
        return None
    step = max(common)
    keys = swept_keys(runs)
    values: dict[tuple, list[float]] = defaultdict(list)
    for run, curve in zip(runs, curves):
        values[setting_of(run, keys)].append(max(v for s, v in curve.items() if s <= step))
    return step, dict(values)


def curves_markdown(root, metrics=CURVE_METRICS) -> str:
    """The learning curves as tables, one per metric: a row per setting, a column per validation.

    Each cell is the mean over seeds (their count in the row label). Lightning logs an epoch-end
    validation at the index of the epoch's last training batch (global step - 1): the validation
    after 500 training steps is logged at 499, and the columns say 500. Empty when no run has a
    CSV log.
    """
    blocks = []
    for metric in metrics:
        curves = sweep_curves(root, metric)
        if not curves:
            continue
        steps = sorted({s for by_step in curves.values() for s in by_step})
        lines = [
            f"`{metric}` after each validation (mean over seeds, from the runs' metrics.csv):",
            "",
            "| setting | " + " | ".join(f"{s + 1:,}" for s in steps) + " |",
            "| --- | " + " | ".join("---:" for _ in steps) + " |",
        ]
        for label, by_step in curves.items():
            seeds = max(len(v) for v in by_step.values())
            cells = [f"{np.mean(by_step[s]):.3f}" if s in by_step else "—" for s in steps]
            lines.append(f"| {label} (n={seeds}) | " + " | ".join(cells) + " |")
        blocks.append("\n".join(lines))
    if not blocks:
        return ""
    return "### Learning curves\n\n" + "\n\n".join(blocks) + "\n"


def plot_curves(root, out_png, metrics=CURVE_METRICS) -> Path | None:
    """One panel per metric, one line per setting (mean over seeds, band = min..max)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per_metric = {m: sweep_curves(root, m) for m in metrics}
    if not any(per_metric.values()):
        return None
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    for ax, (metric, curves) in zip(axes[0], per_metric.items()):
        for label, by_step in curves.items():
            steps = np.array(sorted(by_step))
            values = [by_step[s] for s in steps]
            mean = np.array([np.mean(v) for v in values])
            ax.plot(steps, mean, marker="o", ms=3, label=f"{label} (n={max(len(v) for v in values)})")
            ax.fill_between(steps, [min(v) for v in values], [max(v) for v in values], alpha=0.2)
        ax.set_xlabel("training step")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"learning curves: {Path(root).name}")
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
