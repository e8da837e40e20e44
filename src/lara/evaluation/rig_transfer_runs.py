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
after every evaluation, so an interrupted command resumes where it stopped), and the tables of
lara.analysis.rig_transfer_tables: rig_transfer.md (IoU per condition, mean ± std over seeds, and the
change from the first condition), rig_transfer.csv and rig_transfer.png. A model that cannot
take a condition by construction (a camera-index embedding with a camera removed) is reported
n/a with the reason; any other error is reported as failed, with its message, and the other
evaluations go on.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
import traceback
from pathlib import Path

from lara.analysis import rig_transfer_tables as tables
from lara.analysis.runs import load_runs, run_checkpoint
from lara.atomic import write_json
from lara.embeddings.input import CameraCountError
from lara.evaluation.evaluate_checkpoint import evaluate_checkpoint
from lara.evaluation.rig_changes import Condition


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
    ckpt = run_checkpoint(run, checkpoint)
    key = f"{run.path.relative_to(sweep_dir)}::{cond.name}"
    entry = {"run": str(run.path.resolve()), "overrides": run.overrides, "seed": run.record.seed,
             "condition": cond.spec(), "checkpoint": str(ckpt), "split": split, "noise_seed": noise_seed}
    done = results.get(key)
    if done and done["status"] in ("ok", "n/a") and all(done.get(k) == v for k, v in entry.items()):
        return  # finished with the same checkpoint and condition
    start = time.perf_counter()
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
    entry["wall_time_s"] = time.perf_counter() - start
    results[key] = entry
    write_json(results_path, results)


def write_rig_transfer(
    sweep_dir, conditions: list[Condition], *, trainer_cfg, split="test", checkpoint="best", noise_seed=0,
    out_dir=None, progress=True, min_reference_iou=0.0,
) -> dict:
    """Evaluate (resuming) and write rig_transfer.md / .csv / .png; returns their paths and the results.
    Runs below min_reference_iou under the first condition are left out of the change table."""
    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "rig_transfer"
    results = evaluate_all(sweep_dir, conditions, trainer_cfg=trainer_cfg, split=split, checkpoint=checkpoint,
                           noise_seed=noise_seed, out_dir=out, progress=progress)
    title = sweep_dir.name
    markdown = out / "rig_transfer.md"
    markdown.write_text(tables.to_markdown(results, conditions, title, split, min_reference_iou))
    return {
        "results": results,
        "markdown": markdown,
        "csv": tables.write_csv(results, conditions, out / "rig_transfer.csv", min_reference_iou),
        "plot": tables.plot(results, conditions, out / "rig_transfer.png", title, split),
    }
