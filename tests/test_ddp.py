"""DDP on CPU (gloo, 2 processes) gives the same val IoU as one process on the same data."""

from __future__ import annotations

import json

import lightning as L
import pytest
import torch

from helpers import compose, run_cli

pytestmark = pytest.mark.slow  # DDP: two processes (and a CLI run)
from lara.training.build import build_datamodule, build_module


def validate_iou(strategy, devices, cfg, state):
    dm = build_datamodule(cfg)
    module = build_module(cfg, dm)
    module.load_state_dict(state)
    trainer = L.Trainer(
        accelerator="cpu", devices=devices, strategy=strategy, logger=False,
        enable_progress_bar=False, enable_checkpointing=False,
    )
    return trainer.validate(module, datamodule=dm, verbose=False)[0]


def test_ddp_spawn_val_iou_equals_single_process(in_tmp):
    # 4 val samples, batch 2, 2 processes: every process gets one full batch, no padding.
    cfg = compose(["experiment=tiny", "data.num_val=4", "data.batch_size=2"])
    torch.manual_seed(0)
    dm = build_datamodule(cfg)
    state = build_module(cfg, dm).state_dict()
    one = validate_iou("auto", 1, cfg, state)
    two = validate_iou("ddp_spawn", 2, cfg, state)
    assert one["val/iou"] == pytest.approx(two["val/iou"], abs=1e-6)
    assert one["val/iou_vis40"] == pytest.approx(two["val/iou_vis40"], abs=1e-6)


def test_ddp_cli_run_matches_single_process_eval(tmp_path):
    run_cli(["experiment=tiny", "trainer=ddp_cpu", "hydra.run.dir=ddp"], tmp_path)
    record = json.loads((tmp_path / "ddp" / "metrics.json").read_text())
    # 8 training samples, batch 2 per process, 2 processes: 2 steps in the one epoch
    assert record["status"] == "ok" and record["global_step"] == 2
    last = tmp_path / "ddp" / "checkpoints" / "last.ckpt"
    run_cli([f"ckpt_path={last}", "split=val", "trainer=cpu", "hydra.run.dir=ev"], tmp_path, script="eval.py")
    ev = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert ev["val"]["val/iou"] == pytest.approx(record["final"]["val/iou"], abs=1e-6)
