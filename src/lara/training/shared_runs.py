"""A sweep point that another sweep has already trained: its finished run, copied instead of trained again.

The paper's ablations share their reference: Table 2's right half varies the query embedding
around rays + coords_radial, which is the input-embedding table's `rays` row, and the N / M / L
sensitivities and the visibility setting each hold the default model as one of their values. A
sweep file names where such runs may already be (`reuse_runs_from`: multirun dirs or run archives
docs/results/runs/<sweep>); a point of the sweep whose own dir holds no run looks there for a
finished run (status ok) of exactly its result config (lara.records.config_changes finds no
difference: same seed, same model, same schedule, same data) and takes a copy of it: record,
curves and checkpoints (an archive has none). The copy names its source (`shared_from`), keeps the
source's commit and times, and takes this point's overrides and sweep name, so the report groups it
as this sweep's row. Nothing matches: the point trains as any other.

Not shared: runs that did not finish their schedule with status ok (running, interrupted, capped,
failed) and runs whose config was not recorded. A copy of a copy is shared like any finished run
(its config is the same). A damaged record in a searched dir is warned about and passed over.
Only a sweep point (src/train.py -m) with resume_finished=true looks; resume_finished=false trains.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from lara.records import RESTORED_KEY, SHARED_KEY, RunRecord, config_changes, copy_point

log = logging.getLogger(__name__)


def find_same_run(dirs, config: dict, exclude: Path | None = None) -> tuple[Path, RunRecord] | None:
    """The first run (dirs in the order given, then by path) under `dirs` that finished with status ok
    and the result config `config`; None when there is none. Missing dirs are passed over (an archive
    not restored, a sweep not run), and so is `exclude` (the point's own dir)."""
    for root in map(Path, dirs):
        if not root.is_dir():
            log.info("reuse_runs_from: %s does not exist, not searched", root)
            continue
        for path in sorted(root.rglob("metrics.json")):
            if exclude is not None and path.parent.resolve() == exclude.resolve():
                continue
            try:
                record = RunRecord.read(path)
            except (OSError, ValueError, TypeError) as err:
                log.warning("reuse_runs_from: %s cannot be read, passed over (%s)", path, err)
                continue
            if record.status == "ok" and record.config is not None and not config_changes(record.config, config):
                return path.parent, record
    return None


def copy_run(source: Path, record: RunRecord, target: Path, *, overrides: list, sweep_name: str | None,
             choices: dict) -> RunRecord:
    """Copy the finished run in `source` into the empty point dir `target` as this sweep's point;
    returns the record written there. The record goes last: a copy cut short leaves no metrics.json,
    so the point trains (or copies) again when the sweep is re-run."""
    target.mkdir(parents=True, exist_ok=True)
    data = record.to_dict()
    data.pop(RESTORED_KEY, None)  # restored into the source sweep from its archive: the source is named below
    checkpoints = source / "checkpoints"
    if checkpoints.is_dir():
        # The point's dir holds no checkpoint (else it is no empty point): at most an empty checkpoints/.
        shutil.copytree(checkpoints, target / "checkpoints", dirs_exist_ok=True)
        for key in ("checkpoint_best", "checkpoint_last"):
            if data.get(key) and (checkpoints / Path(data[key]).name).is_file():
                data[key] = str((target / "checkpoints" / Path(data[key]).name).resolve())
    data.update(overrides=list(overrides), sweep_name=sweep_name, choices=choices,
                output_dir=str(target.resolve()), **{SHARED_KEY: str(source.resolve())})
    copy_point(source, data, target)  # the curves, then the record
    return RunRecord.from_dict(data)
