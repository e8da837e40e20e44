"""A sweep's page in docs/results/: its report with the command, the commit, the date and the machine.

`python src/report.py multirun/<sweep> --docs docs/results` writes docs/results/<sweep>.md, so
a measured table in the docs always says how it was made and on what. Reads only the runs'
records (lara.analysis.runs) and the report's markdown.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess
from pathlib import Path

from lara.analysis.runs import Run, parse_overrides

REPO = Path(__file__).resolve().parents[3]


def git_commit(repo: Path = REPO) -> str:
    """The checkout's commit, with `+ uncommitted changes` when its tracked files differ from it."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return f"{commit} + uncommitted changes" if dirty else commit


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
    """`python src/train.py -m sweep=<name>` plus the overrides every run shares (logger=csv, ...)."""
    shared = None
    for run in runs:
        if run.record is None:
            continue
        items = set(parse_overrides(run.record.overrides).items())
        shared = items if shared is None else shared & items
    extra = sorted(f"{k}={v}" for k, v in (shared or set()) if k != "sweep")
    return " ".join(["python src/train.py -m", f"sweep={name}", *extra])


def wall_time(runs: list[Run]) -> str:
    times = [r.record.wall_time_s for r in runs if r.record and r.record.wall_time_s]
    if not times:
        return "not recorded"
    return f"{sum(times) / 60:.0f} min in all ({len(times)} runs, {min(times) / 60:.1f}-{max(times) / 60:.1f} min each)"


def write_docs_page(docs_dir: str | Path, name: str, runs: list[Run], report_markdown: str, sweep_dir: Path,
                    today: dt.date | None = None, beside: list[tuple[str, Path, list[Run]]] = ()) -> Path:
    """docs_dir/<name>.md: a header (command, wall time, commit, date, machine) and the report;
    `beside` = (name, dir, runs) of each sweep whose column the report carries, with its own
    command and wall time."""
    docs_dir = Path(docs_dir)
    docs_dir.mkdir(parents=True, exist_ok=True)
    today = today or dt.date.today()
    beside_args = "".join(f" --beside {root}" for _, root, _ in beside)
    header = [
        f"# {name}",
        "",
        f"- Command: `{sweep_command(name, runs)}`, then `python src/report.py {sweep_dir} --docs {docs_dir}{beside_args}`",
        f"- Wall time: {wall_time(runs)}",
        *(f"- Beside it, `{other}`: `{sweep_command(other, other_runs)}`; wall time {wall_time(other_runs)}"
          for other, _, other_runs in beside),
        f"- Commit: `{git_commit()}`",
        f"- Date: {today.isoformat()}",
        f"- Machine: {machine()}",
        "",
        "Written by `src/report.py --docs`; edit the sweep or the report code, not this page.",
        "",
    ]
    path = docs_dir / f"{name}.md"
    path.write_text("\n".join(header) + report_markdown)
    return path
