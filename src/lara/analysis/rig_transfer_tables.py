"""Rig-transfer tables: results.json of lara.evaluation.rig_transfer_runs -> markdown, CSV and a plot.

Each entry of results.json is one run under one condition: {run, overrides, seed, condition,
status (ok | n/a | failed), iou, reason}. The tables give, per sweep setting and condition, the
IoU in % (mean ± std over seeds) and its change from the first condition; evaluations that did
not happen are listed with their reason. A run whose IoU under the first condition is below
`min_reference_iou` has learnt nothing it could lose, so its zero changes would only pull the
mean change towards 0: it is left out of the change table and named under it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from lara.analysis.runs import SEED_KEY, Run, format_pm, mean_std, setting_label, setting_sort_key, swept_keys


class Condition(Protocol):
    """What the tables read of a rig change (lara.evaluation.rig_changes.Condition has it)."""

    name: str
    about: str

# ----------------------------------------------------------------------------- table


@dataclass
class Cell:
    values: list[float]  # IoU % per seed
    deltas: list[float]  # IoU % minus the first condition's, per seed (runs with both)
    notes: list[str]  # n/a reasons and failures
    low_reference: list[str] = field(default_factory=list)  # first condition only: runs left out of the deltas

    def text(self, values: list[float], signed: bool = False) -> str:
        if values:
            return format_pm(values, signed=signed)
        if self.notes:
            return "n/a" if all(n.startswith("n/a") for n in self.notes) else "failed"
        return "—"


def seed_of(entry: dict, overrides: dict) -> str:
    """An evaluation's seed: recorded in its entry, else its run's seed override."""
    return entry.get("seed", overrides.get(SEED_KEY, "?"))


def tabulate(results: dict, conditions: list[Condition],
             min_reference_iou: float = 0.0) -> tuple[list[str], list[tuple], dict]:
    """(swept keys, row settings in order, {(setting, condition name): Cell}); deltas only for runs
    whose first-condition IoU (a fraction) is at least min_reference_iou."""
    runs = {}
    for entry in results.values():
        runs.setdefault(entry["run"], entry["overrides"])
    keys = swept_keys([Run(Path(p), "ok", o) for p, o in runs.items()])
    first = conditions[0].name
    by_run = {(e["run"], e["condition"]["name"]): e for e in results.values()}
    cells: dict = {}
    settings = sorted({tuple((k, o.get(k, "")) for k in keys) for o in runs.values()}, key=setting_sort_key)
    for path, overrides in runs.items():
        setting = tuple((k, overrides.get(k, "")) for k in keys)
        base = by_run.get((path, first))
        if base is not None and base["status"] == "ok" and base["iou"] < min_reference_iou:
            cells.setdefault((setting, first), Cell([], [], [])).low_reference.append(
                f"seed {seed_of(base, overrides)}: {100.0 * base['iou']:.1f} %")
            base = None  # no deltas for this run
        for cond in conditions:
            cell = cells.setdefault((setting, cond.name), Cell([], [], []))
            e = by_run.get((path, cond.name))
            if e is None:
                continue
            if e["status"] == "ok":
                cell.values.append(100.0 * e["iou"])
                if base is not None and base["status"] == "ok":
                    cell.deltas.append(100.0 * (e["iou"] - base["iou"]))
            else:
                cell.notes.append(f"{e['status']} (seed {seed_of(e, overrides)}): {e.get('reason', '').splitlines()[0] if e.get('reason') else ''}")
    return keys, settings, cells


def to_markdown(results: dict, conditions: list[Condition], title: str, split: str,
                min_reference_iou: float = 0.0) -> str:
    keys, settings, cells = tabulate(results, conditions, min_reference_iou)
    head = " / ".join(keys) or "setting"
    names = [c.name for c in conditions]
    lines = [
        f"## Rig transfer: {title}",
        "",
        f"`{split}/iou` in %, mean ± std over seeds, of each run's checkpoint under each condition.",
        "",
        "| condition | what changes |",
        "| --- | --- |",
        *(f"| {c.name} | {c.about or '—'} |" for c in conditions),
        "",
        f"| {head} | " + " | ".join(names) + " |",
        "| --- | " + " | ".join("---:" for _ in names) + " |",
    ]
    for s in settings:
        lines.append(f"| {setting_label(s)} | " + " | ".join(cells[(s, n)].text(cells[(s, n)].values) for n in names) + " |")
    if len(conditions) > 1:
        lines += [
            "",
            f"Change from `{names[0]}` in IoU points (per seed, then mean ± std):",
            "",
            f"| {head} | " + " | ".join(names[1:]) + " |",
            "| --- | " + " | ".join("---:" for _ in names[1:]) + " |",
        ]
        for s in settings:
            texts = [cells[(s, n)].text(cells[(s, n)].deltas, signed=True) for n in names[1:]]
            lines.append(f"| {setting_label(s)} | " + " | ".join(texts) + " |")
        low = [(s, r) for s in settings for r in cells[(s, names[0])].low_reference]
        if low:
            lines += ["", f"Left out of the changes, their `{names[0]}` IoU below {100.0 * min_reference_iou:g} % "
                      "(nothing learnt to lose): " + "; ".join(f"{setting_label(s)}, {r}" for s, r in low) + "."]
    notes = [(s, n, note) for s in settings for n in names for note in cells[(s, n)].notes]
    if notes:
        lines += ["", "### Not evaluated", ""]
        lines += [f"- {setting_label(s)}, {n}: {note}" for s, n, note in notes]
    return "\n".join(lines) + "\n"


def write_csv(results: dict, conditions: list[Condition], path: Path, min_reference_iou: float = 0.0) -> Path:
    import csv

    keys, settings, cells = tabulate(results, conditions, min_reference_iou)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*(keys or ["setting"]), "condition", "iou_mean", "iou_std", "delta_mean", "delta_std", "runs", "not_evaluated"])
        for s in settings:
            for c in conditions:
                cell = cells[(s, c.name)]
                writer.writerow([
                    *([v for _, v in s] or ["all runs"]), c.name,
                    *(_mean_std(cell.values)), *(_mean_std(cell.deltas)), len(cell.values), len(cell.notes),
                ])
    return path


def _mean_std(values: list[float]) -> tuple[str, str]:
    return tuple("" if math.isnan(x) else f"{x:.3f}" for x in mean_std(values))


def plot(results: dict, conditions: list[Condition], path: Path, title: str, split: str) -> Path:
    """Grouped bars: one group per sweep setting, one bar per condition (mean ± std over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys, settings, cells = tabulate(results, conditions)
    width = 0.8 / len(conditions)
    top = 1.0
    fig, ax = plt.subplots(figsize=(max(5.0, 1.0 * len(settings) * len(conditions) * 0.35 + 3), 3.8))
    for i, c in enumerate(conditions):
        xs, means, stds = [], [], []
        for j, s in enumerate(settings):
            v = cells[(s, c.name)].values
            if v:
                xs.append(j - 0.4 + width * (i + 0.5))
                mean, std = mean_std(v)
                means.append(mean)
                stds.append(0.0 if math.isnan(std) else std)
        ax.bar(xs, means, width, yerr=stds, capsize=2, label=c.name)
        top = max([top] + [m + e for m, e in zip(means, stds)])
    ax.set_ylim(0, 1.35 * top)  # headroom: the legend sits above the bars
    ax.set_xticks(range(len(settings)), [setting_label(s) for s in settings], rotation=20, ha="right")
    ax.set_xlabel(" / ".join(keys) or "setting")
    ax.set_ylabel(f"{split}/iou (%)")
    ax.set_title(f"rig transfer: {title}")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=min(len(conditions), 3))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
