"""Sweep -> table and plot: read every run's `metrics.json` under a multirun dir, average over seeds.

Runs are read as records (lara.analysis.runs, lara.records): the keys that vary between
runs, other than the seed, are the swept keys; the runs sharing their values form one row
(mean ± sample std over seeds). Only `status == "ok"` runs enter the mean (and, if asked, runs
stopped by max_minutes, status capped, which are otherwise counted and listed); failed runs,
points that never wrote a result and records that cannot be read (damaged) are counted so a
broken sweep is visible, not hidden. Under the table: each row's difference from the reference
row, paired by seed, and the verdicts of the sweep's findings (lara.analysis.findings).

IoUs are stored as fractions and reported in percent, like the paper. The paper's nuScenes
numbers sit in `PAPER_IOU`, keyed by (swept key, value), so the CPU-scale twin of a sweep gets
the same column as its paper-scale original. Other sweeps of the same grid (`--beside`, e.g. the
azimuth-bias twin of a geometry-free sweep) get a column each, matched by setting.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from lara.analysis.curves import curves_markdown, plot_curves, step_matched
from lara.analysis.docs_page import write_docs_page, write_page
from lara.analysis.findings import SweepFindings, all_findings, all_findings_markdown, findings_markdown, judge_sweep
from lara.analysis.paper import PAPER_FINDINGS, PAPER_IOU
from lara.analysis.run_archive import archive_dir, archive_runs
from lara.analysis.runs import (
    DAMAGED,
    Run,
    counted_statuses,
    format_pm,
    is_number,
    load_runs,
    mean_std,
    metric_percent,
    placed,
    setting_label,
    setting_of,
    setting_sort_key,
    swept_keys,
    with_grid_points,
)
from lara.paths import SWEEPS_DIR

DEFAULT_METRIC = "best.val/iou"


@dataclass
class Row:
    """One sweep point averaged over seeds; values in percent."""

    setting: tuple[tuple[str, str], ...]  # ((key, value), ...) in swept-key order
    values: list[float]  # the metric of each ok run
    n_failed: int
    n_missing: int
    paper: float | None
    secondary: list[float] = field(default_factory=list)  # val/iou_vis40 alongside
    steps: list[int] = field(default_factory=list)  # training steps of each ok run (a max_minutes cap shows here)

    @property
    def steps_label(self) -> str:
        if not self.steps:
            return "—"
        lo, hi = min(self.steps), max(self.steps)
        return f"{lo:,}" if lo == hi else f"{lo:,}–{hi:,}"

    @property
    def label(self) -> str:
        return setting_label(self.setting)

    @property
    def n_ok(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return mean_std(self.values)[0]

    @property
    def std(self) -> float:
        # Sample std over seeds; undefined for a single run (shown as no error bar).
        return mean_std(self.values)[1]


@dataclass
class Beside:
    """Another sweep over the same swept keys, shown as a column beside ours (matched by setting)."""

    name: str
    root: Path
    values: dict[tuple, list[float]]  # setting -> the metric (in %) of each of its counted runs
    runs: list[Run]

    def of(self, row: Row) -> list[float]:
        return self.values.get(row.setting, [])


@dataclass
class Summary:
    name: str
    metric: str
    keys: list[str]
    rows: list[Row]
    failed: list[Run]
    missing: list[Run]
    num_runs: int
    capped: list[Run] = field(default_factory=list)  # stopped by max_minutes
    include_capped: bool = False  # whether the capped runs are in the means
    beside: list[Beside] = field(default_factory=list)  # other sweeps' columns (beside_sweep)
    damaged: list[Run] = field(default_factory=list)  # metrics.json files that cannot be read
    findings: SweepFindings | None = None  # paired differences and the claims' verdicts (lara.analysis.findings)

    @property
    def key_label(self) -> str:
        """The swept keys as a table header or axis label ("setting" when nothing varies)."""
        return " / ".join(self.keys) or "setting"


def sweep_name(runs: list[Run], root: Path) -> str:
    names = {r.record.sweep_name for r in runs if r.record and r.record.sweep_name}
    return names.pop() if len(names) == 1 else root.name


def summarise(runs: list[Run], metric: str = DEFAULT_METRIC, name: str = "sweep", include_capped: bool = False,
              keys: list[str] | None = None) -> Summary:
    """Group runs by their swept-key values (or by `keys`) and average the metric (in %) over seeds.

    Runs stopped by max_minutes (status capped) did not train their schedule: they stay out of
    the means unless `include_capped`, and the report says how many it left out.
    """
    counted = counted_statuses(include_capped)
    if not runs:
        raise ValueError(f"sweep {name!r}: no runs found (no metrics.json and no .hydra dirs)")
    keys = swept_keys(runs) if keys is None else keys
    secondary = metric.rsplit("/", 1)[0] + "/iou_vis40" if metric.endswith("/iou") else None
    groups: dict[tuple, list[Run]] = {}
    for run in placed(runs):
        setting = setting_of(run, keys)
        groups.setdefault(setting, []).append(run)
    rows = []
    for setting in sorted(groups, key=setting_sort_key):
        members = groups[setting]
        ok = [r for r in members if r.status in counted]
        values, extra = [], []
        steps = [int(r.record.global_step) for r in ok if r.record.global_step is not None]
        for r in ok:
            values.append(metric_percent(r, metric))
            s = r.record.metric(secondary) if secondary else None
            if s is not None:
                extra.append(100.0 * s)
        paper = PAPER_IOU.get(setting[0]) if len(setting) == 1 else None
        rows.append(
            Row(
                setting=setting,
                values=values,
                n_failed=sum(r.status == "failed" for r in members),
                n_missing=sum(r.status not in ("ok", "capped", "failed") for r in members),
                paper=paper,
                secondary=extra,
                steps=steps,
            )
        )
    return Summary(
        name=name,
        metric=metric,
        keys=keys,
        rows=rows,
        failed=[r for r in runs if r.status == "failed"],
        missing=[r for r in runs if r.status not in ("ok", "capped", "failed", DAMAGED)],
        num_runs=len(runs),
        capped=[r for r in runs if r.status == "capped"],
        include_capped=include_capped,
        damaged=[r for r in runs if r.status == DAMAGED],
    )


def beside_sweep(root: str | Path, summary: Summary, include_capped: bool = False) -> Beside:
    """The sweep under `root` as a column beside `summary`: same metric, same swept keys."""
    root = Path(root)
    runs = load_runs(root)
    name = sweep_name(runs, root)
    if name == summary.name:
        raise ValueError(f"--beside {root}: it is the sweep {summary.name} itself")
    # Its settings must be ours: it sweeps no key we do not (one finished setting sweeps none),
    # and every run names each of our keys.
    extra = [k for k in swept_keys(runs) if k not in summary.keys]
    unnamed = sorted({k for r in placed(runs) for k in summary.keys if k not in r.overrides})
    if extra or unnamed:
        raise ValueError(f"--beside {root}: {name} sweeps {swept_keys(runs)}"
                         + (f", runs without {unnamed}" if unnamed else "")
                         + f"; {summary.name} sweeps {summary.keys}: only a sweep of the same grid can stand beside it")
    other = summarise(runs, metric=summary.metric, name=name, include_capped=include_capped, keys=summary.keys)
    return Beside(other.name, root, {row.setting: row.values for row in other.rows}, runs)


def run_counts(summary: Summary) -> str:
    """'12 runs in the sweep: 10 ok, 2 missing': the not-started and unfinished points are in the
    total, so the sentence says how many of them have a result."""
    ok = (summary.num_runs - len(summary.capped) - len(summary.failed) - len(summary.missing)
          - len(summary.damaged))
    parts = [f"{ok} ok"] + [f"{len(runs)} {what}" for runs, what in
                            ((summary.capped, "capped"), (summary.failed, "failed"), (summary.missing, "missing"),
                             (summary.damaged, "damaged"))
                            if runs]
    return f"{summary.num_runs} runs in the sweep: {', '.join(parts)}"


def to_markdown(summary: Summary) -> str:
    """The paper-style table: ours (mean ± std over seeds) beside the paper's nuScenes number."""
    head = summary.key_label
    beside_head = "".join(f" IoU ({b.name}) | runs ({b.name}) |" for b in summary.beside)
    lines = [
        f"## {summary.name}",
        "",
        f"Metric: `{summary.metric}` in %, mean ± std over seeds; {run_counts(summary)}.",
        *([f"Beside it: {', '.join(f'`{b.name}`' for b in summary.beside)} (the same metric, same settings)."]
          if summary.beside else []),
        "",
        f"| {head} | IoU (ours) | IoU vis>40% (ours) | runs | steps | failed | missing |{beside_head} paper (nuScenes) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |" + " ---: | ---: |" * len(summary.beside) + " ---: |",
    ]
    for row in summary.rows:
        paper = f"{row.paper:.1f}" if row.paper is not None else "—"
        beside = "".join(f" {format_pm(b.of(row))} | {len(b.of(row))} |" for b in summary.beside)
        lines.append(
            f"| {row.label} | {format_pm(row.values)} | {format_pm(row.secondary)} | {row.n_ok} | {row.steps_label} | {row.n_failed} "
            f"| {row.n_missing} |{beside} {paper} |"
        )
    notes = [PAPER_FINDINGS[k] for k in summary.keys if k in PAPER_FINDINGS]
    if notes:
        lines += ["", *(f"Note: {n}." for n in notes)]
    if summary.findings is not None:
        lines += ["", findings_markdown(summary.findings).rstrip("\n")]
    if summary.capped:
        lines += ["", "### Runs stopped by max_minutes (status capped)", ""]
        if summary.include_capped:
            lines.append(f"{len(summary.capped)} capped run(s) are in the means above (--include-capped):")
        else:
            lines.append(f"{len(summary.capped)} capped run(s) are left out of the means above "
                         "(they did not train their full schedule; src/report.py --include-capped puts them in):")
        lines.append("")
        for run in summary.capped:
            overrides = " ".join(f"{k}={v}" for k, v in run.overrides.items())
            lines.append(f"- `{overrides}`: stopped at step {run.record.global_step:,}")
    if summary.failed:
        lines += ["", "### Failed runs", ""]
        for run in summary.failed:
            first = (run.error or "no error recorded").strip().splitlines()[0]
            overrides = " ".join(f"{k}={v}" for k, v in run.overrides.items())
            lines.append(f"- `{overrides}`: {first}")
    if summary.missing:
        lines += ["", "### Unfinished runs (no result yet: re-run the sweep to fill them in)", ""]
        for run in summary.missing:
            overrides = " ".join(f"{k}={v}" for k, v in run.overrides.items())
            lines.append(f"- `{overrides}` ({run.status})")
    if summary.damaged:
        lines += ["", "### Damaged records (left out: re-run their points, or mend the files)", ""]
        lines += [f"- {run.problem.splitlines()[0]}" for run in summary.damaged]
    return "\n".join(lines) + "\n"


def to_mermaid(summary: Summary) -> str:
    """The plot as a Mermaid `xychart-beta` block: text that GitHub renders as a chart.

    It lets report.md (and the README tables copied from it) carry the plot without committing
    a generated image. Mermaid has no error bars or legend: the title names the series and the
    table beside it carries the std. Ours are bars (categorical) or a line (numeric key); the
    paper's numbers are a line, drawn only when every row has one (a line cannot skip a point).
    """
    rows = [r for r in summary.rows if r.n_ok]
    if not rows:
        return ""
    labels = ", ".join(f'"{r.label}"' for r in rows)
    ours = ", ".join(f"{r.mean:.1f}" for r in rows)
    paper = [r.paper for r in rows]
    with_paper = all(p is not None for p in paper)
    # A beside sweep is drawn only when it has every row (a series cannot skip a point).
    beside = [b for b in summary.beside if all(b.of(r) for r in rows)]
    beside_means = [[mean_std(b.of(r))[0] for r in rows] for b in beside]
    top = max([r.mean for r in rows] + ([p for p in paper if p is not None] if with_paper else [])
              + [m for means in beside_means for m in means])
    numeric = is_numeric(summary)
    kind = "line" if numeric else "bars"
    names = ", ".join(["ours", *(b.name for b in beside)])
    series = f"{kind} = {names} (mean over seeds, in that order)" if beside else f"{kind} = ours (mean over seeds)"
    if with_paper:
        series += ", line = paper (nuScenes)"
    lines = [
        "```mermaid",
        "xychart-beta",
        f'    title "{summary.name}: {series}"',
        f'    x-axis "{summary.key_label}" [{labels}]',
        f'    y-axis "{summary.metric} (%)" 0 --> {10 * math.ceil(top / 10 + 0.25):.0f}',
        f"    {'line' if numeric else 'bar'} [{ours}]",
        *(f"    {'line' if numeric else 'bar'} [{', '.join(f'{m:.1f}' for m in means)}]" for means in beside_means),
    ]
    if with_paper:
        lines.append(f"    line [{', '.join(f'{p:.1f}' for p in paper)}]")
    return "\n".join(lines + ["```"]) + "\n"


def step_matched_markdown(summary: Summary, step: int, values: dict[tuple, list[float]]) -> str:
    """The table of `curves.step_matched`: best IoU up to a step that every run reached."""
    head = summary.key_label
    lines = [
        f"### Step for step: best `{summary.metric.split('.', 1)[1]}` up to step {step:,}",
        "",
        f"The runs stopped at different steps (a `max_minutes` cap); step {step:,} is the last validation",
        "that every run reached. In %, mean ± std over seeds.",
        "",
        f"| {head} | IoU (ours) up to step {step:,} | runs |",
        "| --- | ---: | ---: |",
    ]
    for row in summary.rows:
        ours = [100.0 * v for v in values.get(row.setting, [])]
        lines.append(f"| {row.label} | {format_pm(ours)} | {len(ours)} |")
    return "\n".join(lines) + "\n"


def write_csv(summary: Summary, path: str | Path) -> Path:
    path = Path(path)
    columns = [*(summary.keys or ["setting"]), "iou_mean", "iou_std", "iou_vis40_mean", "iou_vis40_std",
               "runs", "steps_min", "steps_max", "failed", "missing", "paper_iou",
               *(f"{b.name}_{c}" for b in summary.beside for c in ("iou_mean", "iou_std", "runs"))]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in summary.rows:
            writer.writerow([
                *([v for _, v in row.setting] or [row.label]),
                _fmt(row.mean), _fmt(row.std), *(_fmt(x) for x in mean_std(row.secondary)),
                row.n_ok, min(row.steps, default=""), max(row.steps, default=""), row.n_failed, row.n_missing,
                "" if row.paper is None else row.paper,
                *(x for b in summary.beside for x in (*(_fmt(v) for v in mean_std(b.of(row))), len(b.of(row)))),
            ])
    return path


def _fmt(x: float) -> str:
    return "" if math.isnan(x) else f"{x:.3f}"


def _mean_and_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample std for an error bar (std 0 for a single run)."""
    mean, std = mean_std(values)
    return mean, 0.0 if math.isnan(std) else std


def is_numeric(summary: Summary) -> bool:
    """A single swept key with numeric values (N, M, L): plot a curve, not bars."""
    return len(summary.keys) == 1 and all(is_number(r.setting[0][1]) for r in summary.rows)


def plot(summary: Summary, path: str | Path) -> Path:
    """IoU against a numeric key with error bars, or bars (ours, paper) for categorical choices."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    rows = [r for r in summary.rows if r.n_ok]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(summary.rows) + 2), 3.5))
    std = [_mean_and_std(r.values)[1] for r in rows]
    if is_numeric(summary):
        xs = [float(r.setting[0][1]) for r in rows]
        ax.errorbar(xs, [r.mean for r in rows], yerr=std, marker="o", capsize=4, label="ours (mean ± std)")
        if xs and min(xs) > 0 and max(xs) / min(xs) >= 8:
            ax.set_xscale("log", base=2)  # N = 64..512 spreads evenly on a log axis
        ax.set_xticks(xs, [r.setting[0][1] for r in rows])
        ax.set_xlabel(summary.keys[0])
        for b in summary.beside:
            pts = [(float(r.setting[0][1]), *_mean_and_std(b.of(r))) for r in summary.rows if b.of(r)]
            ax.errorbar([x for x, _, _ in pts], [m for _, m, _ in pts], yerr=[s for *_, s in pts],
                        marker="s", capsize=4, linestyle="--", label=f"{b.name} (mean ± std)")
    else:
        labels = [r.label for r in summary.rows]
        idx = {r.label: i for i, r in enumerate(summary.rows)}
        has_paper = any(r.paper is not None for r in summary.rows)
        # Bars side by side in each setting: ours, each beside sweep, the paper.
        n_series = 1 + len(summary.beside) + has_paper
        width = 0.8 / n_series if n_series > 1 else 0.6
        offsets = [(k - (n_series - 1) / 2) * width for k in range(n_series)]
        ax.bar([idx[r.label] + offsets[0] for r in rows], [r.mean for r in rows], width, yerr=std, capsize=4,
               label="ours (mean ± std)")
        for k, b in enumerate(summary.beside, start=1):
            pts = [(idx[r.label], *_mean_and_std(b.of(r))) for r in summary.rows if b.of(r)]
            ax.bar([i + offsets[k] for i, _, _ in pts], [m for _, m, _ in pts], width,
                   yerr=[s for *_, s in pts], capsize=4, label=f"{b.name} (mean ± std)")
        if has_paper:
            paper = [(i, r.paper) for i, r in enumerate(summary.rows) if r.paper is not None]
            ax.bar([i + offsets[-1] for i, _ in paper], [p for _, p in paper], width, color="0.7",
                   label="paper (nuScenes)")
        ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right")
        ax.set_xlabel(summary.key_label)
    ax.set_ylabel(f"{summary.metric} (%)")
    ax.set_title(summary.name)
    ax.grid(alpha=0.3)
    beside_tops = [sum(_mean_and_std(b.of(r))) for b in summary.beside for r in summary.rows if b.of(r)]
    top = max([r.mean + s for r, s in zip(rows, std)] + [r.paper or 0.0 for r in summary.rows] + beside_tops + [1.0])
    if not is_numeric(summary):
        ax.set_ylim(0, 1.25 * top)  # headroom so the legend does not cover the bars
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(root: str | Path, out_dir: str | Path | None = None, metric: str = DEFAULT_METRIC,
                 include_capped: bool = False, docs_dir: str | Path | None = None,
                 beside: list[str | Path] = (), sweeps_dir: str | Path | None = None) -> dict:
    """Table and Mermaid chart (report.md), table (report.csv) and plot (report.png) of a sweep;
    with `docs_dir`, also its page docs_dir/<sweep>.md (lara.analysis.docs_page); each sweep dir in
    `beside` (same swept keys) adds its column. The points of the sweep's file in `sweeps_dir`
    (default: the repo's sweeps/) that have no run dir are listed as not started."""
    root = Path(root)
    runs = load_runs(root)
    name = sweep_name(runs, root)
    sweeps_dir = SWEEPS_DIR if sweeps_dir is None else Path(sweeps_dir)
    runs = with_grid_points(runs, name, sweeps_dir, root)
    summary = summarise(runs, metric=metric, name=name, include_capped=include_capped)
    summary.beside = [beside_sweep(other, summary, include_capped=include_capped) for other in beside]
    summary.findings = judge_sweep(runs, name, sweeps_dir, metric=metric, include_capped=include_capped)
    out = Path(out_dir) if out_dir is not None else root
    out.mkdir(parents=True, exist_ok=True)
    markdown = out / "report.md"
    chart = to_mermaid(summary)
    text = to_markdown(summary) + (f"\n{chart}" if chart else "")
    stopped_apart = len({s for row in summary.rows for s in row.steps}) > 1
    if stopped_apart and metric.startswith("best."):  # add the step-for-step comparison
        matched = step_matched(root, metric.split(".", 1)[1])
        if matched is not None:
            text += "\n" + step_matched_markdown(summary, *matched)
    curves = curves_markdown(root)
    if curves:
        text += "\n" + curves
    markdown.write_text(text)
    page = archived = None
    if docs_dir is not None:
        page = write_docs_page(docs_dir, summary.name, runs, text, root,
                               beside=[(b.name, b.root, b.runs) for b in summary.beside])
        archived = archive_runs(root, runs, archive_dir(docs_dir, summary.name))

    return {
        "summary": summary,
        "markdown": markdown,
        "docs_page": page,
        "archived": archived,
        "csv": write_csv(summary, out / "report.csv"),
        "plot": plot(summary, out / "report.png"),
        "curves": plot_curves(root, out / "curves.png"),
    }


def write_findings(multirun_root: str | Path, out_dir: str | Path | None = None, metric: str = DEFAULT_METRIC,
                   include_capped: bool = False, docs_dir: str | Path | None = None,
                   sweeps_dir: str | Path | None = None) -> dict:
    """findings.md in `out_dir` (default: `multirun_root`): one table of the findings of every sweep
    with a findings file in `sweeps_dir`/findings/ and runs in `multirun_root`/<sweep>/, and the
    names of those without runs; with `docs_dir`, also docs_dir/findings.md with its command,
    commit, date and machine."""
    root = Path(multirun_root)
    if not root.is_dir():
        raise FileNotFoundError(f"multirun dir {root} does not exist")
    sweeps_dir = SWEEPS_DIR if sweeps_dir is None else Path(sweeps_dir)
    judged, without_runs = all_findings(root, sweeps_dir, metric, include_capped)
    text = all_findings_markdown(judged, without_runs, root, metric)
    out = Path(out_dir) if out_dir is not None else root
    out.mkdir(parents=True, exist_ok=True)
    markdown = out / "findings.md"
    markdown.write_text(text)
    page = None
    if docs_dir is not None:
        out_arg = f" --out {out_dir}" if out_dir is not None else ""
        command = f"python src/report.py --findings {root}{out_arg} --docs {docs_dir}"
        page = write_page(Path(docs_dir) / "findings.md", "Findings: the paper's claims on our runs",
                          [f"- Command: `{command}`"], text, "src/report.py --findings")
    return {"findings": judged, "without_runs": without_runs, "markdown": markdown, "docs_page": page}
