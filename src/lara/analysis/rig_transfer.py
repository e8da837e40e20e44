"""Rig transfer: evaluate every finished run of a sweep on changed camera rigs, in one table.

    python src/rig_transfer.py sweep_dir=multirun/input_embeddings_cpu

The paper argues that ray embeddings let a model survive a change of camera rig. This puts it
to the test: each run's checkpoint (best by val IoU) is evaluated under every condition of
conf/rig_transfer.yaml, e.g. cameras moved or raised (new images, calibration known),
calibration wrong by a few degrees (same images), a camera removed. A condition is

    data:                 keys merged into the run's own data config, e.g. {rig: raised}
    drop_cameras:         cameras removed from every sample, e.g. [CAM_BACK]
    extrinsic_noise_deg:  std of a random yaw / pitch / roll added to each camera's calibration
    about:                one line for the table

Results go to `<sweep_dir>/rig_transfer/`: results.json (one entry per run x condition, written
after every evaluation, so an interrupted command resumes where it stopped), rig_transfer.md
(IoU per condition, mean ± std over seeds, and the change from the first condition),
rig_transfer.csv and rig_transfer.png. A model that cannot take a condition by construction
(a camera-index embedding with a camera removed) is reported n/a with the reason; any other
error is reported as failed, with its message, and the other evaluations go on.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lara.analysis.runs import SEED_KEY, Run, format_pm, load_runs, mean_std, setting_label, setting_sort_key, swept_keys
from lara.atomic import write_json
from lara.embeddings.input import CameraCountError

CONDITION_KEYS = ("about", "data", "drop_cameras", "extrinsic_noise_deg")


@dataclass(frozen=True)
class Condition:
    name: str
    about: str = ""
    data: dict = field(default_factory=dict)
    drop_cameras: tuple[str, ...] = ()
    extrinsic_noise_deg: float = 0.0

    def spec(self) -> dict:
        """What results.json records, to tell a finished evaluation from a changed condition."""
        d = asdict(self)
        d["drop_cameras"] = list(self.drop_cameras)
        return d


def parse_conditions(conditions: dict) -> list[Condition]:
    """{name: {data, drop_cameras, extrinsic_noise_deg, about}} -> [Condition], in the given order."""
    if not conditions:
        raise ValueError("conditions is empty: name at least one (see conf/rig_transfer.yaml)")
    out = []
    for name, spec in conditions.items():
        spec = dict(spec or {})
        unknown = sorted(set(spec) - set(CONDITION_KEYS))
        if unknown:
            raise ValueError(f"conditions.{name}: unknown key(s) {unknown}; a condition has {list(CONDITION_KEYS)}")
        noise = float(spec.get("extrinsic_noise_deg", 0.0))
        if noise < 0:
            raise ValueError(f"conditions.{name}.extrinsic_noise_deg must be >= 0, got {noise}")
        out.append(
            Condition(
                name=str(name),
                about=str(spec.get("about", "")),
                data=dict(spec.get("data") or {}),
                drop_cameras=tuple(spec.get("drop_cameras") or ()),
                extrinsic_noise_deg=noise,
            )
        )
    return out


def run_checkpoint(run: Run, which: str) -> Path:
    key = {"best": "checkpoint_best", "last": "checkpoint_last"}.get(which)
    if key is None:
        raise ValueError(f"checkpoint must be best or last, got {which!r}")
    path = getattr(run.record, key)
    if not path:
        raise FileNotFoundError(f"{run.path / 'metrics.json'} names no {key}")
    return Path(path)


def evaluate_all(
    sweep_dir,
    conditions: list[Condition],
    *,
    trainer_cfg,
    split: str = "test",
    checkpoint: str = "best",
    noise_seed: int = 0,
    out_dir=None,
    progress: bool = True,
) -> dict:
    """Evaluate every ok run of the sweep under every condition; returns {entry key: result}."""
    from tqdm import tqdm

    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "rig_transfer"
    out.mkdir(parents=True, exist_ok=True)
    runs = [r for r in load_runs(sweep_dir) if r.status == "ok"]
    if not runs:
        raise ValueError(f"{sweep_dir}: no finished (status ok) runs to evaluate")
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}

    todo = [(run, cond) for run in runs for cond in conditions]
    with _lightning_info_hidden():
        for run, cond in tqdm(todo, desc="rig transfer", unit="eval", disable=not progress):
            _evaluate_one(run, cond, results, results_path, sweep_dir=sweep_dir, trainer_cfg=trainer_cfg, split=split,
                          checkpoint=checkpoint, noise_seed=noise_seed, out=out)
    current = {str(r.path.relative_to(sweep_dir)) for r in runs}
    return {k: v for k, v in results.items() if k.split("::")[0] in current}


@contextlib.contextmanager
def _lightning_info_hidden():
    """Lightning logs its device and tips banner (INFO) for every Trainer: 5 lines per evaluation."""
    import lightning.pytorch  # noqa: F401  (sets its logger's level when first imported)

    logger = logging.getLogger("lightning.pytorch")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def _evaluate_one(run, cond, results, results_path, *, sweep_dir, trainer_cfg, split, checkpoint, noise_seed, out):
    """Evaluate one run under one condition into `results` (skipped when already done)."""
    from lara.training.run import evaluate_checkpoint

    ckpt = run_checkpoint(run, checkpoint)
    key = f"{run.path.relative_to(sweep_dir)}::{cond.name}"
    entry = {"run": str(run.path), "overrides": run.overrides, "seed": run.record.seed,
             "condition": cond.spec(), "checkpoint": str(ckpt), "split": split, "noise_seed": noise_seed}
    done = results.get(key)
    if done and done["status"] in ("ok", "n/a") and all(done.get(k) == v for k, v in entry.items()):
        return  # finished with the same checkpoint and condition
    try:
        values = evaluate_checkpoint(
            ckpt,
            trainer_cfg=trainer_cfg,
            split=split,
            data_updates=cond.data,
            drop_cameras=cond.drop_cameras,
            extrinsic_noise_deg=cond.extrinsic_noise_deg,
            noise_seed=noise_seed,
            quiet=True,
            output_dir=out,
        )
        entry.update(status="ok", iou=float(values[f"{split}/iou"]), values=values)
    except CameraCountError as err:  # the model cannot take this rig by construction
        entry.update(status="n/a", reason=str(err))
    except Exception as err:  # recorded, and the other evaluations go on
        entry.update(status="failed", reason=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
    results[key] = entry
    write_json(results_path, results)


# ----------------------------------------------------------------------------- table


@dataclass
class Cell:
    values: list[float]  # IoU % per seed
    deltas: list[float]  # IoU % minus the first condition's, per seed (runs with both)
    notes: list[str]  # n/a reasons and failures

    def text(self, values: list[float], signed: bool = False) -> str:
        if values:
            return format_pm(values, signed=signed)
        if self.notes:
            return "n/a" if all(n.startswith("n/a") for n in self.notes) else "failed"
        return "—"


def tabulate(results: dict, conditions: list[Condition]) -> tuple[list[str], list[tuple], dict]:
    """(swept keys, row settings in order, {(setting, condition name): Cell})."""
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
                seed = e.get("seed", overrides.get(SEED_KEY, "?"))
                cell.notes.append(f"{e['status']} (seed {seed}): {e.get('reason', '').splitlines()[0] if e.get('reason') else ''}")
    return keys, settings, cells


def to_markdown(results: dict, conditions: list[Condition], title: str, split: str) -> str:
    keys, settings, cells = tabulate(results, conditions)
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
    notes = [(s, n, note) for s in settings for n in names for note in cells[(s, n)].notes]
    if notes:
        lines += ["", "### Not evaluated", ""]
        lines += [f"- {setting_label(s)}, {n}: {note}" for s, n, note in notes]
    return "\n".join(lines) + "\n"


def write_csv(results: dict, conditions: list[Condition], path: Path) -> Path:
    import csv

    keys, settings, cells = tabulate(results, conditions)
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


def write_rig_transfer(
    sweep_dir, conditions: list[Condition], *, trainer_cfg, split="test", checkpoint="best", noise_seed=0,
    out_dir=None, progress=True,
) -> dict:
    """Evaluate (resuming) and write rig_transfer.md / .csv / .png; returns their paths and the results."""
    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "rig_transfer"
    results = evaluate_all(sweep_dir, conditions, trainer_cfg=trainer_cfg, split=split, checkpoint=checkpoint,
                           noise_seed=noise_seed, out_dir=out, progress=progress)
    title = sweep_dir.name
    markdown = out / "rig_transfer.md"
    markdown.write_text(to_markdown(results, conditions, title, split))
    return {
        "results": results,
        "markdown": markdown,
        "csv": write_csv(results, conditions, out / "rig_transfer.csv"),
        "plot": plot(results, conditions, out / "rig_transfer.png", title, split),
    }
