"""The runs of a sweep as training recorded them, grouped into settings; mean ± std over seeds.

A sweep point is identified by its Hydra overrides (`RunRecord.overrides`). The keys that vary
between runs, other than the seed and the result-neutral keys, are the swept keys; the runs
sharing their values form one setting.
"""

from __future__ import annotations

import itertools
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import yaml
from omegaconf import OmegaConf

from lara.analysis.paper import PAPER_IOU
from lara.paths import SWEEPS_DIR
from lara.records import RunRecord, is_result_neutral

SEED_KEY = "seed"
NOT_STARTED = "not started"  # a point of the sweep file's grid with no run dir at all
DAMAGED = "damaged"  # a metrics.json that cannot be read as a record (cut short, edited by hand)


@dataclass
class Run:
    """One sweep point: its record as written by training, or none (a point that never wrote one)."""

    path: Path
    status: str  # a RunRecord status, or missing (no metrics.json at all)
    overrides: dict[str, str]
    record: RunRecord | None = None
    problem: str | None = None  # why a damaged record could not be read, naming its file

    @property
    def error(self) -> str | None:
        return self.record.error if self.record else None


def run_checkpoint(run: Run, which: str) -> Path:
    """The run's best (by val IoU) or last checkpoint, as its metrics.json names it."""
    key = {"best": "checkpoint_best", "last": "checkpoint_last"}.get(which)
    if key is None:
        raise ValueError(f"checkpoint must be best or last, got {which!r}")
    path = getattr(run.record, key) if run.record else None
    if not path:
        raise FileNotFoundError(f"{run.path / 'metrics.json'} names no {key}")
    return Path(path)


def parse_overrides(overrides: list[str]) -> dict[str, str]:
    """["latents.N=64", "+x=1"] -> {"latents.N": "64", "x": "1"} (Hydra's +/++ prefixes dropped)."""
    out = {}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not of the form key=value")
        key, value = item.split("=", 1)
        out[key.lstrip("+~")] = value
    return out


def load_runs(root: str | Path) -> list[Run]:
    """Every run under `root`: dirs with a metrics.json, and Hydra job dirs that lack one."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"multirun dir {root} does not exist")
    runs = []
    for metrics_path in sorted(root.rglob("metrics.json")):
        try:
            record = RunRecord.read(metrics_path)
            runs.append(Run(metrics_path.parent, record.status, parse_overrides(record.overrides), record))
        except (OSError, ValueError, TypeError) as err:
            # One damaged file must not hide the rest of the sweep: it is listed, like a failed run.
            problem = str(err) if str(err).startswith(str(metrics_path)) else f"{metrics_path}: {err}"
            runs.append(Run(metrics_path.parent, DAMAGED, hydra_overrides(metrics_path.parent), problem=problem))
    # A job killed before writing anything (OOM, SLURM timeout) still left its .hydra dir.
    done = {r.path for r in runs}
    for overrides_path in sorted(root.rglob(".hydra/overrides.yaml")):
        job_dir = overrides_path.parent.parent
        if job_dir not in done:
            runs.append(Run(job_dir, "missing", hydra_overrides(job_dir)))
    return runs


def hydra_overrides(job_dir: Path) -> dict[str, str]:
    """The point of a Hydra job dir from its .hydra/overrides.yaml ({} when there is none)."""
    path = job_dir / ".hydra" / "overrides.yaml"
    return parse_overrides(yaml.safe_load(path.read_text()) or []) if path.is_file() else {}


def placed(runs: list[Run]) -> list[Run]:
    """The runs whose sweep point is known: all but damaged records with no .hydra dir beside them
    (they are counted and listed, but an unknown point would read as a setting of its own)."""
    return [r for r in runs if r.status != DAMAGED or r.overrides]


def counted_statuses(include_capped: bool) -> tuple[str, ...]:
    """The statuses whose metric enters a mean or a test: ok, and capped if asked (a run stopped by
    max_minutes did not train its schedule)."""
    return ("ok", "capped") if include_capped else ("ok",)


def metric_percent(run: Run, metric: str) -> float:
    """A counted run's metric in percent; ValueError naming its file when the record lacks it."""
    value = run.record.metric(metric)
    if value is None:
        raise ValueError(f"{run.path / 'metrics.json'}: status {run.status} but no {metric!r}")
    return 100.0 * value


def seed_of(run: Run) -> str:
    """The run's seed: its override, else the seed its record says it ran with."""
    return str(run.overrides.get(SEED_KEY, run.record.seed if run.record else None))


def sweep_grid(sweep: str, sweeps_dir: Path = SWEEPS_DIR) -> dict[str, list[str]]:
    """hydra.sweeper.params of a sweep file: key -> values."""
    path = Path(sweeps_dir) / f"{sweep}.yaml"
    if not path.exists():
        known = ", ".join(p.stem for p in sorted(Path(sweeps_dir).glob("*.yaml")))
        raise ValueError(f"unknown sweep {sweep!r}: no {path} (sweeps: {known})")
    params = OmegaConf.load(path).hydra.sweeper.params
    return {str(k): [v.strip() for v in str(vals).split(",")] for k, vals in params.items()}


def not_started(runs: list[Run], grid: dict[str, list[str]], root: Path) -> list[Run]:
    """The points of `grid` that no run in `runs` is: a sweep stopped, or launched on part of its
    grid, leaves no dir for them, so only the sweep file knows they are missing. Each gets the
    overrides every run shares (sweep=..., an override given to the whole launch), so it groups
    with its setting and adds no swept key. Runs that swept values of their own (`sweep=sensitivity_N_cpu
    latents.N=16,32`) did not run the file's grid: then nothing is listed."""
    runs = placed(runs)
    if not runs:
        return []
    if any(r.overrides.get(k, v[0]) not in v for r in runs for k, v in grid.items()):
        return []
    shared = {k: v for k, v in runs[0].overrides.items()
              if k not in grid and all(r.overrides.get(k) == v for r in runs)}
    seen = {tuple(r.overrides.get(k) for k in grid) for r in runs}
    missing = []
    for values in itertools.product(*grid.values()):
        if values not in seen:
            point = dict(zip(grid, values))
            name = ",".join(f"{k}={v}" for k, v in sorted(point.items()))  # Hydra's job dir name
            missing.append(Run(Path(root) / name, NOT_STARTED, {**shared, **point}))
    return missing


def with_grid_points(runs: list[Run], sweep: str, sweeps_dir: Path, root: Path) -> list[Run]:
    """`runs` and, when sweeps_dir holds the sweep's file, its grid's points without a run (as
    not_started rows): a sweep's page and the findings table both count them, so a claim over the
    grid's range (rising from 64 to 512) is not narrowed to the values that ran."""
    if not (Path(sweeps_dir) / f"{sweep}.yaml").is_file():
        return runs
    return runs + not_started(runs, sweep_grid(sweep, sweeps_dir), root)


def swept_keys(runs: list[Run]) -> list[str]:
    """Override keys whose value differs between runs, seed and result-neutral keys excluded, in first-seen order."""
    runs = placed(runs)
    keys: list[str] = []
    for run in runs:
        keys += [k for k in run.overrides if k not in keys]
    keys = [k for k in keys if k != SEED_KEY and not is_result_neutral(k)]
    return [k for k in keys if len({r.overrides.get(k) for r in runs}) > 1]


def setting_of(run: Run, keys: list[str]) -> tuple[tuple[str, str], ...]:
    """((key, value), ...) of a run for the swept keys: the runs of one setting differ only in seed."""
    return tuple((k, run.overrides.get(k, "")) for k in keys)


def setting_label(setting: tuple[tuple[str, str], ...]) -> str:
    """(("input_emb", "rays"),) -> "rays"; several keys -> "k1=v1, k2=v2"."""
    if not setting:
        return "all runs"
    if len(setting) == 1:
        return setting[0][1]
    return ", ".join(f"{k}={v}" for k, v in setting)


def is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def setting_sort_key(setting: tuple[tuple[str, str], ...]):
    # Numbers ascending; named choices in the paper's table order, then alphabetically.
    key = []
    for k, v in setting:
        if is_number(v):
            key.append((0, float(v), ""))
        else:
            paper_order = [val for (pk, val) in PAPER_IOU if pk == k]
            rank = paper_order.index(v) if v in paper_order else len(paper_order)
            key.append((1, rank, v))
    return key


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample std over seeds (std NaN for one value, both NaN for none)."""
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else math.nan


def format_pm(values: list[float], signed: bool = False) -> str:
    """'34.1 ± 1.2' (mean ± sample std), '34.1' for one value, '—' for none."""
    if not values:
        return "—"
    mean, std = mean_std(values)
    text = f"{mean:+.1f}" if signed else f"{mean:.1f}"
    return f"{text} ± {std:.1f}" if len(values) > 1 else text
