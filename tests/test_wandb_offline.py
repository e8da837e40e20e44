"""A real tiny offline W&B run: what its summary and history hold is what the dashboard and the
sweep files read; prediction pictures as W&B images and, without W&B, as PNGs (train and eval)."""

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from lara.analysis.dashboard import STEP_KEY, build_workspace, known_sweeps, panel_keys, sweep_distance_bands
from lara.records import IMAGE_KEY, MASKS_KEY, band_name
from lara.training.callbacks import PNG_DIR
from lara.visualise import SEPARATOR, TITLE_HEIGHT, example_image, example_panels

from helpers import REPO

SWEEP = "input_embeddings_cpu"  # the tiny run is a point of this sweep, with its distance bands


def wandb_records(path: Path):
    """The protobuf Records of a run-*.wandb file (W&B's LevelDB-style log: 7-byte file header
    ':W&B' 0xBEE1 version, then 32 KiB blocks of chunks with a 7-byte header crc32, length, type
    FULL=1 / FIRST=2 / MIDDLE=3 / LAST=4)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    ident, magic, _ = struct.unpack("<4sHB", data[:7])
    assert ident == b":W&B" and magic == 0xBEE1, f"{path} is not a W&B transaction log"
    block, pos, parts = 32768, 7, b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # block trailer: padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if kind == 0:  # zero padding to the end of the block
            pos += block - pos % block
            continue
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        parts = chunk if kind in (1, 2) else parts + chunk
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(parts)
            yield record


def offline_run_keys(run_dir: Path) -> tuple[dict, set[str]]:
    """(final summary with nested values as `key.sub`, every key logged in history) of the run."""
    (log,) = run_dir.glob("wandb/offline-run-*/run-*.wandb")
    summary, history = {}, set()
    for record in wandb_records(log):
        kind = record.WhichOneof("record_type")
        if kind == "summary":
            for item in record.summary.update:
                key = ".".join(item.nested_key) if item.nested_key else item.key
                value = json.loads(item.value_json)
                if isinstance(value, dict) and not key.startswith(("val/bev", "test/bev")):
                    summary.update({f"{key}.{k}": v for k, v in value.items()})
                else:
                    summary[key] = value
        elif kind == "history":
            history.update(item.key or item.nested_key[0] for item in record.history.item)  # media: nested
    return summary, history


def run_cli(args, cwd, script="train.py", wandb_mode="disabled"):
    env = {"WANDB_MODE": wandb_mode, "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd),
           "PYTHONPATH": os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, str(REPO / "src" / script), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env=env)
    assert proc.returncode == 0, f"{script} {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return proc


@pytest.fixture(scope="module")
def offline_run(tmp_path_factory):
    """One sweep point of SWEEP, tiny, two tasks, logged to an offline W&B run."""
    tmp = tmp_path_factory.mktemp("wandb")
    bands = json.dumps([list(b) for b in sweep_distance_bands(SWEEP)])
    run_cli(["experiment=tiny", f"sweep={SWEEP}", "input_emb=rays", "seed=0", "trainer.max_steps=8",
             "trainer.max_epochs=2", "callbacks.bev_examples.every_n_val=1", "data.tasks=[vehicle,drivable]",
             f"metrics.distance_bands={bands}", "logger=wandb", "hydra.run.dir=wb"], tmp, wandb_mode="offline")
    run_dir = tmp / "wb"
    summary, history = offline_run_keys(run_dir)
    return run_dir, summary, history


def test_every_summary_key_the_dashboard_and_the_sweeps_read_is_in_the_run(offline_run):
    run_dir, summary, history = offline_run
    record = json.loads((run_dir / "metrics.json").read_text())
    keys = panel_keys(build_workspace(SWEEP, "e", "lara-lab"))
    assert keys["summary"] <= set(summary), sorted(keys["summary"] - set(summary))
    assert keys["history"] <= history, sorted(keys["history"] - history)
    assert keys["x"] == {STEP_KEY} and STEP_KEY in history
    for path in sorted((REPO / "sweeps" / "wandb").glob("*.yaml")):
        assert yaml.safe_load(path.read_text())["metric"]["name"] in summary, path.name
    # Other sweeps read the same keys but for their own distance bands.
    bands_of = {f"best/val/{band_name(lo, hi)}" for s in known_sweeps() for lo, hi in sweep_distance_bands(s)}
    for sweep in known_sweeps():
        assert panel_keys(build_workspace(sweep, "e", "p"))["summary"] - bands_of <= set(summary), sweep
    # best/... is the validation metrics.json calls best, for every val IoU key (bands included).
    best = record["best"]
    val_ious = {k for k in best if k.startswith("val/") and "iou" in k}
    assert {f"val/{band_name(lo, hi)}" for lo, hi in sweep_distance_bands(SWEEP)} | {"val/iou_drivable"} <= val_ious
    for key in val_ious:
        assert summary[f"best/{key}"] == pytest.approx(best[key], abs=1e-6), key
    assert summary["best/step"] == best["step"]
    assert not any(k.startswith("val/iou") and "." in k for k in summary)  # no {"max": ...} left to misread


def test_offline_run_is_named_by_its_sweep_point(offline_run):
    run_dir, _, _ = offline_run
    (log,) = run_dir.glob("wandb/offline-run-*/run-*.wandb")
    (run,) = [r.run for r in wandb_records(log) if r.WhichOneof("record_type") == "run"]
    # Hydra's override dirname: the point's swept keys and the test's own overrides, sorted,
    # without the keys that leave the result alone (sweep, logger, ...).
    parts = run.display_name.split(",")
    assert "input_emb=rays" in parts and "seed=0" in parts and "trainer.max_steps=8" in parts
    assert not any(p.startswith(("sweep=", "logger")) for p in parts)
    assert run.run_group == SWEEP and run.project == "lara-lab"


def test_run_names():
    from omegaconf import OmegaConf

    from lara.training.build import run_name

    point = OmegaConf.create({"name": "lara", "sweep_name": SWEEP})
    assert run_name(point, {"input_emb": "rays"}, "input_emb=rays,seed=0") == "input_emb=rays,seed=0"
    single = OmegaConf.create({"name": "lara", "sweep_name": None})
    choices = {"experiment": None, "input_emb": "rays", "query": "coords", "data": "simscenes"}
    assert run_name(single, choices, "") == "lara:input_emb=rays,query=coords"
    assert run_name(single, choices, "latents.N=64,query=fourier") == "lara:input_emb=rays,latents.N=64,query=fourier"


def test_wandb_pictures_have_captions_and_masks_of_every_task(offline_run):
    run_dir, summary, _ = offline_run
    captions = summary[f"{IMAGE_KEY}.captions"]
    assert "sample simscenes-val-" in captions[0] and "step 8" in captions[0]
    assert "vehicle" in captions[0] and "drivable" in captions[0] and "IoU" in captions[0]
    assert summary[f"{MASKS_KEY}.count"] == 2  # one BEV per task
    assert all(set(m) == {"ground_truth", "prediction"} for m in summary[f"{MASKS_KEY}.all_masks"])


def test_example_picture_has_titled_panels_for_every_task():
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (32, 64, 3), dtype=np.uint8) for _ in range(6)]
    cameras = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT")
    targets = np.zeros((2, 20, 20), np.float32)
    targets[1, :10] = 1  # drivable: the forward half (display: the top half)
    probs = np.full((2, 20, 20), 0.2, np.float32)
    tasks = ("vehicle", "drivable")
    panels = example_panels(images, cameras, targets, probs, tasks, sample_ious=[0.5, 0.25])
    assert [t for t, _ in panels] == ["cameras", "ground truth: vehicle", "prediction: vehicle (IoU 0.500)",
                                      "ground truth: drivable", "prediction: drivable (IoU 0.250)"]
    picture = example_image(images, cameras, targets, probs, tasks, header="val sample x, step 3")
    assert picture.shape == (2 * TITLE_HEIGHT + 200, sum(p.shape[1] for _, p in panels) + 4 * SEPARATOR, 3)
    # The drivable ground truth panel (4th) is coloured at the bottom (i < 10 is behind the ego).
    x0 = sum(p.shape[1] for _, p in panels[:3]) + 3 * SEPARATOR
    gt = picture[2 * TITLE_HEIGHT:, x0:x0 + panels[3][1].shape[1]]
    assert gt[-20:, 5:-5].max() > 0 and gt[:20, 5:-5].max() == 0


def panel_count(png: np.ndarray) -> int:
    """Panels of a picture: runs of columns between all-white separator columns below the titles."""
    white = (png[2 * TITLE_HEIGHT:] == 255).all(axis=(0, 2))
    return int(np.sum(white[1:] & ~white[:-1])) + 1


def test_csv_run_and_eval_write_the_picture_as_png(tmp_path):
    run_cli(["experiment=tiny", "logger=csv", "data.tasks=[vehicle,drivable]", "hydra.run.dir=run"], tmp_path)
    pngs = sorted((tmp_path / "run" / PNG_DIR).glob("*.png"))
    assert [p.name.split("_")[0] for p in pngs] == ["test", "val"]  # val every 2nd validation, and the test
    assert "lr-AdamW" in (tmp_path / "run" / "metrics.csv").read_text().splitlines()[0]  # LearningRateMonitor
    run_cli([f"ckpt_path={tmp_path}/run/checkpoints/last.ckpt", "eval.drop_cameras=[CAM_BACK]", "hydra.run.dir=ev"],
            tmp_path, script="eval.py")
    (png,) = (tmp_path / "ev" / PNG_DIR).glob("test_step*.png")
    picture = cv2.imread(str(png))
    assert picture.shape[0] == 2 * TITLE_HEIGHT + 200
    assert panel_count(picture) == 1 + 2 * 2  # cameras, then ground truth and prediction of both tasks
