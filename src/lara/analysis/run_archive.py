"""A sweep's finished runs kept beside its docs page, so the page can be rebuilt and the sweep
continued on another machine.

`python src/report.py multirun/<sweep> --docs docs/results` writes, beside docs/results/<sweep>.md,
docs/results/runs/<sweep>/<point>/metrics.json (and metrics.csv, the learning curves) of every run
that ended (trained its schedule, or failed): the records the page was computed from, small text files, no weights.
From a clean checkout:

    python src/report.py docs/results/runs/<sweep>            # the page's table, from its records
    python src/report.py multirun/<sweep> --restore docs/results/runs/<sweep>
    python src/train.py -m sweep=<sweep> ...                  # trains only the points not restored

A restored point is a finished point of the sweep: a re-launch skips it when its result config is
still the one recorded (lara.training.resume), and trains it again, keeping the old files aside,
when the code's config has changed since. A restored record holds `restored_from`, so a page says
how many of its runs were trained elsewhere; it has no checkpoints (a study that needs them, such as
src/attention.py, names the missing file).
"""

from __future__ import annotations

from pathlib import Path

from lara.analysis.runs import Run
from lara.records import FINISHED, RESTORED_KEY, SHARED_KEY, RunRecord, copy_point

ARCHIVE_DIR = "runs"  # docs_dir/runs/<sweep>/
# A run that stopped mid-schedule (running, interrupted) continues from its checkpoint, which is not
# archived: only runs that ended are. A failed one is kept so the rebuilt page lists it too.
ARCHIVED = (*FINISHED, "failed")


def archive_dir(docs_dir: str | Path, sweep: str) -> Path:
    return Path(docs_dir) / ARCHIVE_DIR / sweep


def is_restored(run: Run) -> bool:
    """Restored from an archive, and not a copy of another sweep's run (is_shared says where that was trained)."""
    return bool(run.record and run.record.extra.get(RESTORED_KEY)) and not is_shared(run)


def is_shared(run: Run) -> bool:
    """A copy of another sweep's identical run (reuse_runs_from): trained, and its time counted, there."""
    return bool(run.record and run.record.extra.get(SHARED_KEY))


def archive_runs(root: str | Path, runs: list[Run], dest: str | Path) -> list[Path]:
    """Copy the record (and curves) of every run under `root` that ended (ARCHIVED) into `dest`, each at its
    path relative to `root`; an archived point is replaced by the live run of the same point.
    Returns the archived run dirs."""
    root, dest = Path(root), Path(dest)
    archived = []
    for run in runs:
        if run.record is None or run.status not in ARCHIVED:
            continue
        target = dest / run.path.relative_to(root)
        if target.resolve() == run.path.resolve():
            archived.append(target)  # the report was made from the archive itself
            continue
        data = run.record.to_dict()
        data.pop(RESTORED_KEY, None)  # archived again after a restore: the archive is where it lives
        copy_point(run.path, data, target)
        archived.append(target)
    return archived


def restore_runs(archive: str | Path, root: str | Path) -> tuple[list[Path], list[Path]]:
    """Copy each archived run of `archive` into `root` at the same relative path, unless that point
    already holds a metrics.json (a live run is never replaced). Returns (restored, kept) run dirs
    under `root`. ValueError naming the file for an archived record that cannot be read."""
    archive, root = Path(archive), Path(root)
    if not archive.is_dir():
        raise FileNotFoundError(f"archive dir {archive} does not exist")
    sources = sorted(archive.rglob("metrics.json"))
    if not sources:
        raise ValueError(f"{archive} holds no metrics.json: not a run archive (docs/results/{ARCHIVE_DIR}/<sweep>)")
    records = [(path, RunRecord.read(path)) for path in sources]  # every file read before one is copied
    restored, kept = [], []
    for path, record in records:
        target = root / path.parent.relative_to(archive)
        if (target / "metrics.json").exists():
            kept.append(target)
            continue
        copy_point(path.parent, {**record.to_dict(), RESTORED_KEY: str(archive)}, target)
        restored.append(target)
    return restored, kept


def provenance(runs: list[Run]) -> str | None:
    """One line for a docs page whose runs were partly or wholly restored or copied from another sweep:
    how many, from where, and the commits that trained the restored ones; None when every run was
    trained in this multirun dir."""
    restored = [r for r in runs if is_restored(r)]
    shared = [r for r in runs if is_shared(r)]
    if not restored and not shared:
        return None
    parts = []
    if restored:
        commits = sorted({(r.record.commit or "not recorded") for r in restored})
        parts.append(f"{len(restored)} of the runs restored from `{restored[0].record.extra[RESTORED_KEY]}` "
                     f"(trained at commit {', '.join(f'`{c}`' for c in commits)})")
    if shared:
        sources = sorted({Path(r.record.extra[SHARED_KEY]).parent.name for r in shared})
        parts.append(f"{len(shared)} copied from the identical runs of {', '.join(f'`{s}`' for s in sources)} "
                     "(`reuse_runs_from`: trained there, their time counted there)")
    here = sum(1 for r in runs if r.record and not is_restored(r) and not is_shared(r))
    return ", ".join(parts) + f", {here} trained in this dir"
