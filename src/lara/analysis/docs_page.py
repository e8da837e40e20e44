"""Measured pages in docs/results/: a tool's markdown with the command, the wall time, the commit,
the date and the machine.

`python src/report.py multirun/<sweep> --docs docs/results` writes docs/results/<sweep>.md, and
`src/attention.py` / `src/rig_transfer.py` with `sweep_dir=... docs_dir=docs/results` write
docs/results/<sweep>_attention.md / <sweep>_rig_transfer.md, so a measured table in the docs
always says how it was made and on what. Reads only the runs' records (lara.analysis.runs) and
the tools' markdown.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from pathlib import Path

from lara.analysis.run_archive import archive_dir, is_shared, provenance
from lara.analysis.runs import Run, load_runs, parse_overrides
from lara.paths import git_commit


def machine() -> str:
    """CPU model, core count, GPU (if torch sees one), OS and torch version, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    parts = [f"{cpu}, {os.cpu_count()} cores"]
    try:
        import torch

        if torch.cuda.is_available():
            parts.append(f"GPU {torch.cuda.get_device_name(0)} x {torch.cuda.device_count()}")
        else:
            parts.append("no GPU")
        parts.append(f"torch {torch.__version__}")
    except ImportError:
        pass
    parts.append(platform.platform(terse=True))
    return "; ".join(parts)


def sweep_command(name: str, runs: list[Run]) -> str:
    """`python src/train.py -m sweep=<file>` plus the overrides every run shares (logger=csv, ...).
    The sweep file is the runs' own `sweep=` override: a sweep renamed with `sweep_name=` still
    names the file it ran (and its `sweep_name=`); `name` when the runs do not name one."""
    shared = None
    for run in runs:
        if run.record is None:
            continue
        items = set(parse_overrides(run.record.overrides).items())
        shared = items if shared is None else shared & items
    shared = dict(shared or set())
    extra = sorted(f"{k}={v}" for k, v in shared.items() if k != "sweep")
    return " ".join(["python src/train.py -m", f"sweep={shared.get('sweep', name)}", *extra])


def busy_minutes(runs: list[Run]) -> tuple[float, int] | None:
    """(minutes, runs): how long the machine was busy with the runs that recorded their start and
    end, the union of their [started_at, ended_at] (runs side by side count once, the gaps
    between sessions not at all); None when no run recorded both."""
    spans = sorted((dt.datetime.fromisoformat(r.record.started_at), dt.datetime.fromisoformat(r.record.ended_at))
                   for r in runs if r.record and r.record.started_at and r.record.ended_at)
    if not spans:
        return None
    busy, (start, end) = 0.0, spans[0]
    for s, e in spans[1:]:
        if s > end:  # a gap: the merged span so far is closed
            busy, start = busy + (end - start).total_seconds(), s
        end = max(end, e)
    return (busy + (end - start).total_seconds()) / 60, len(spans)


def wall_time(runs: list[Run]) -> str:
    """The runs' summed wall time and the machine's busy time: with points side by side the first
    is larger, and a reader planning a sweep needs both."""
    ended = [r for r in runs if r.record and r.record.status != "running"]  # a running point's time is partial
    # A copy of another sweep's run cost this sweep nothing: its time is that sweep's.
    copied = len([r for r in ended if is_shared(r)])
    ended = [r for r in ended if not is_shared(r)]
    times = [r.record.wall_time_s for r in ended if r.record.wall_time_s]
    not_counted = f"; {copied} runs copied from another sweep (`reuse_runs_from`) not counted" if copied else ""
    if not times:
        return "not recorded" + not_counted
    text = (f"{sum(times) / 60:.0f} min summed over {len(times)} runs "
            f"({min(times) / 60:.1f}-{max(times) / 60:.1f} min each){not_counted}")
    if running := len([r for r in runs if r.record and r.record.status == "running"]):
        text += f"; {running} recorded as running (or killed) not counted"
    busy = busy_minutes(ended)
    if busy is None:
        return text + "; the runs did not record when they ran, so the machine's busy time is not known"
    minutes, counted = busy
    who = "the machine was busy" if counted == len(times) else \
        f"the {counted} runs that recorded when they ran kept the machine busy"
    return text + f"; {who} {minutes:.0f} min (runs side by side counted once)"


def write_page(path: str | Path, title: str, header: list[str], body: str, written_by: str,
               today: dt.date | None = None) -> Path:
    """A measured page in docs/: `# title`, the header lines (command, wall time, ...), the commit,
    date and machine, which tool wrote it, then the body (the tool's markdown, unchanged)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    today = today or dt.date.today()
    lines = [
        f"# {title}",
        "",
        *header,
        f"- Commit: `{git_commit()}`",
        f"- Date: {today.isoformat()}",
        f"- Machine: {machine()}",
        "",
        f"Written by `{written_by}`; edit the code that measures, not this page.",
        "",
    ]
    path.write_text("\n".join(lines) + "\n" + body.lstrip("\n"))
    return path


def write_docs_page(docs_dir: str | Path, name: str, runs: list[Run], report_markdown: str, sweep_dir: Path,
                    today: dt.date | None = None, beside: list[tuple[str, Path, list[Run]]] = ()) -> Path:
    """docs_dir/<name>.md: a header (command, wall time, commit, date, machine) and the report;
    `beside` = (name, dir, runs) of each sweep whose column the report carries, with its own
    command and wall time."""
    beside_args = "".join(f" --beside {root}" for _, root, _ in beside)
    header = [
        f"- Command: `{sweep_command(name, runs)}`, then `python src/report.py {sweep_dir} --docs {docs_dir}{beside_args}`",
        f"- Wall time: {wall_time(runs)}",
        *([f"- Runs: {restored}"] if (restored := provenance(runs)) else []),
        f"- Records: `{archive_dir(docs_dir, name)}` (`python src/report.py {archive_dir(docs_dir, name)}` "
        f"rebuilds this table; `--restore` continues the sweep from them)",
        *(f"- Beside it, `{other}`: `{sweep_command(other, other_runs)}`; wall time {wall_time(other_runs)}"
          for other, _, other_runs in beside),
    ]
    return write_page(Path(docs_dir) / f"{name}.md", name, header, report_markdown, "src/report.py --docs", today)


def write_study_page(docs_dir: str | Path, sweep_dir: str | Path, kind: str, script: str, overrides: list[str],
                     entries: list[dict], markdown: str) -> Path:
    """docs_dir/<sweep>_<kind>.md for a study of a sweep's checkpoints (src/attention.py,
    src/rig_transfer.py with docs_dir=...): its command, the summed wall time of its entries, the
    sweep's own training command, and the study's markdown."""
    name = Path(sweep_dir).name
    times = [e["wall_time_s"] for e in entries if e.get("wall_time_s") is not None]
    untimed = len(entries) - len(times)
    # Each entry's own time, whichever invocation made it (a re-run evaluates only what results.json lacks).
    wall = f"{sum(times) / 60:.1f} min summed over {len(times)} evaluations" if times else "not recorded"
    if untimed:
        wall += f"; {untimed} evaluation(s) made before times were recorded"
    header = [
        f"- Command: `python src/{script} {' '.join(overrides)}`",
        f"- Wall time: {wall}",
        f"- The checkpoints: `{sweep_command(name, load_runs(sweep_dir))}`",
    ]
    return write_page(Path(docs_dir) / f"{name}_{kind}.md", f"{name}: {kind.replace('_', ' ')}", header, markdown,
                      f"src/{script} docs_dir=...")
