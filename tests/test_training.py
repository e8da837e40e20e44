"""Training end to end on tiny SimScenes: every embedding pair, CLI, resume, failures, eval, DDP."""

from __future__ import annotations

import json
import re

import pytest
import torch
from hydra.utils import instantiate

from helpers import compose, hydra_job, only_run_dir, run_cli
from lara.training.build import build_datamodule, build_module
from lara.training.module import BEST_MONITOR

INPUTS = ["rays", "plucker", "cam_idx", "fourier", "petr", "rays_cam_idx_fourier", "cam_idx_fourier"]
QUERIES = ["coords_radial", "coords", "fourier", "learned"]


def tiny_batch(cfg):
    dm = build_datamodule(cfg)
    dm.prepare_data()
    dm.setup("fit")
    return dm, next(iter(dm.train_dataloader()))


@pytest.fixture(scope="module")
def tiny_data():
    return tiny_batch(compose(["experiment=tiny"]))


@pytest.mark.parametrize("input_emb", INPUTS)
@pytest.mark.parametrize("query", QUERIES)
def test_every_embedding_pair_composes_and_takes_a_training_step(input_emb, query, tiny_data):
    dm, batch = tiny_data
    cfg = compose(["experiment=tiny", f"input_emb={input_emb}", f"query={query}"])
    torch.manual_seed(0)
    module = build_module(cfg, dm)
    opt = torch.optim.AdamW(module.parameters(), lr=1e-3)
    logits = module(batch)
    assert logits.shape == batch["bev"].shape
    loss = module.loss(logits, batch["bev"])
    loss.backward()
    assert torch.isfinite(loss)
    grads = [p.grad for p in module.model.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    opt.step()


@pytest.mark.parametrize("experiment", ["paper_setting2_vis0", "paper_setting1_vis40", "paper_setting2_vis40"])
def test_paper_experiments_compose_and_build(experiment):
    cfg = compose([f"experiment={experiment}", "data.dataroot=/nonexistent", "encoder.pretrained=false"])
    from lara.geometry import BevGrid
    from lara.training.build import build_model

    grid = BevGrid.from_config(cfg.grid)
    assert cfg.latents.N == 256 and cfg.latents.M == 256 and cfg.latents.L == 4
    assert cfg.azimuth_bias.kappa == 0 and cfg.decoder.residual is False and cfg.latents.init_std == 0.02
    model = build_model(cfg, num_cameras=6, grid=grid, num_outputs=1, image_size=(224, 480))
    n = sum(p.numel() for p in model.parameters())
    assert 5e6 < n < 40e6
    assert grid.shape == ((400, 200) if "setting1" in experiment else (200, 200))


@pytest.mark.slow  # subprocess CLI run
def test_cli_train_writes_metrics_checkpoints_and_resumes(tmp_path):
    run_cli(["experiment=tiny", "logger=csv"], tmp_path)
    run_dir = only_run_dir(tmp_path / "outputs")
    record = json.loads((run_dir / "metrics.json").read_text())
    assert record["status"] == "ok" and record["global_step"] == 4
    assert 0.0 <= record["best"]["val/iou"] <= 1.0 and record["test"]["test/iou"] is not None
    assert record["num_params"] > 0 and record["train_samples_per_s"] > 0
    assert re.fullmatch(r"[0-9a-f]{40}( \+ uncommitted changes)?", record["commit"])  # the code that trained it
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    last = run_dir / "checkpoints" / "last.ckpt"
    assert last.is_file() and record["checkpoint_last"] == str(last)
    # Every checkpoint train writes opens with weights_only=True (no allow-list needed).
    assert torch.load(last, weights_only=True)["global_step"] == 4
    assert isinstance(torch.load(record["checkpoint_best"], weights_only=True)["lara_config"], dict)
    assert record["checkpoint_tested"] == record["checkpoint_best"]  # test_checkpoint: best, the default
    # resume from last.ckpt for 2 more steps: global step continues from 4
    run_cli(["experiment=tiny", "logger=none", f"ckpt_path={last}", "trainer.max_steps=6", "trainer.max_epochs=3", "hydra.run.dir=resumed"], tmp_path)
    resumed = json.loads((tmp_path / "resumed" / "metrics.json").read_text())
    assert resumed["status"] == "ok" and resumed["global_step"] == 6

    # eval with a dropped camera and calibration noise
    run_cli([f"ckpt_path={last}", "eval.drop_cameras=[CAM_BACK]", "eval.extrinsic_noise_deg=2.0", "hydra.run.dir=ev"], tmp_path, script="eval.py")
    ev = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert ev["status"] == "ok" and ev["drop_cameras"] == ["CAM_BACK"] and 0.0 <= ev["test"]["test/iou"] <= 1.0


@pytest.mark.slow  # subprocess CLI run
def test_bad_input_messages(tmp_path):
    p = run_cli(["experiment=tiny", "input_emb=nope"], tmp_path, check=False)
    assert p.returncode != 0 and "input_emb" in p.stderr and "rays" in p.stderr  # lists valid options
    p = run_cli(["experiment=tiny", f"ckpt_path={tmp_path}/missing.ckpt"], tmp_path, check=False)
    assert p.returncode != 0 and "missing.ckpt" in p.stderr
    bad = tmp_path / "corrupt.ckpt"
    bad.write_bytes(b"not a checkpoint")
    p = run_cli([f"ckpt_path={bad}"], tmp_path, script="eval.py", check=False)
    assert p.returncode != 0 and "corrupt.ckpt" in p.stderr


def test_no_wall_clock_cap_by_default():
    assert compose([]).max_minutes is None


@pytest.mark.slow  # subprocess CLI run
def test_a_run_stopped_by_max_minutes_is_recorded_as_capped(tmp_path):
    p = run_cli(["experiment=tiny", "logger=none", "max_minutes=0.0001", "hydra.run.dir=c"], tmp_path)
    record = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert record["status"] == "capped" and record["stopped_by"] == "max_minutes"
    assert 1 <= record["global_step"] < 4 and record["final"]["step"] == record["global_step"]
    assert "did NOT train its full schedule: max_minutes=0.0001 stopped it at step" in p.stdout + p.stderr
    for ckpt in (tmp_path / "c" / "checkpoints").iterdir():  # Lightning's Timer state opens with weights_only
        assert "callbacks" in torch.load(ckpt, weights_only=True)


@pytest.mark.slow  # subprocess CLI run
def test_failed_run_is_recorded(tmp_path):
    p = run_cli(["experiment=tiny", "fail_for_test=true", "hydra.run.dir=failed"], tmp_path, check=False)
    assert p.returncode != 0
    record = json.loads((tmp_path / "failed" / "metrics.json").read_text())
    assert record["status"] == "failed" and "fail_for_test" in record["error"]


def test_non_finite_loss_stops_with_clear_error(in_tmp, tiny_data):
    from lara.training.module import NonFiniteLossError

    dm, batch = tiny_data
    cfg = compose(["experiment=tiny"])
    module = build_module(cfg, dm)
    with torch.no_grad():
        next(module.model.parameters()).fill_(float("nan"))
    module.log = lambda *a, **k: None
    with pytest.raises(NonFiniteLossError, match="non-finite training loss"):
        module.training_step(batch, 0)


@pytest.mark.parametrize("variant", ["paper", "init_std", "residual", "azimuth", "azimuth_std", "all"])
def test_trainability_variants_set_exactly_their_keys(variant):
    cfg = compose([f"trainability={variant}"])
    expected = {
        "paper": (0.02, False, 0.0),
        "init_std": (1.0, False, 0.0),
        "residual": (0.02, True, 0.0),
        "azimuth": (0.02, False, 16.0),
        "azimuth_std": (1.0, False, 16.0),
        "all": (1.0, True, 16.0),
    }[variant]
    assert (cfg.latents.init_std, cfg.decoder.residual, cfg.azimuth_bias.kappa) == expected


@pytest.mark.slow  # subprocess CLI run
def test_wandb_logger_offline_run_finishes(tmp_path):
    proc = run_cli(["experiment=tiny", "logger=wandb", "hydra.run.dir=wb"], tmp_path, wandb_mode="offline")
    assert "Traceback" not in proc.stderr
    record = json.loads((tmp_path / "wb" / "metrics.json").read_text())
    assert record["status"] == "ok"
    offline_runs = list((tmp_path / "wb" / "wandb").glob("offline-run-*"))
    assert len(offline_runs) == 1  # uploadable later with `wandb sync`


def test_train_in_process_takes_one_step_and_records_it(tmp_path):
    """train(cfg), the function src/train.py runs, in this process (the CLI runs are in the slow suite)."""
    from lara.training.run import train

    with hydra_job(["experiment=tiny", "trainer.fast_dev_run=true"], tmp_path / "run") as cfg:
        record = train(cfg)
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert record.status == saved["status"] == "ok" and saved["global_step"] == 1
    assert saved["choices"]["experiment"] == "tiny" and saved["overrides"] == ["experiment=tiny", "trainer.fast_dev_run=true"]


def test_what_a_run_records_is_the_model_it_built(tmp_path):
    """The sizes in metrics.json (hparams, config, tags, name, parameter count) are those of the
    model the run trained: a model built from the recorded config alone has the same shapes."""
    import torch
    from omegaconf import OmegaConf

    from lara.data.bev import BevGrid
    from lara.training.build import build_model, run_tags
    from lara.training.run import train

    overrides = ["experiment=tiny", "trainer.max_steps=1", "scheduler.warmup_steps=0", "run_test=false", "latents.N=6", "latents.M=16", "latents.L=2",
                 "decoder.heads=1", "decoder.query_dim=8"]
    with hydra_job(overrides, tmp_path / "run") as cfg:
        train(cfg)
        tags = run_tags(cfg, {})
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert {k: saved["hparams"][k] for k in ("latents.N", "latents.M", "latents.L")} == {
        "latents.N": 6, "latents.M": 16, "latents.L": 2}
    assert {"N=6", "M=16", "L=2"} <= set(tags)
    recorded = OmegaConf.create({})
    for key, value in saved["config"].items():
        OmegaConf.update(recorded, key, value, force_add=True)
    grid = BevGrid.from_config(recorded.grid)
    rebuilt = build_model(recorded, num_cameras=6, grid=grid, num_outputs=1, image_size=recorded.data.image_size)
    assert tuple(rebuilt.latents.shape) == (6, 16) and len(rebuilt.self_blocks) == 2
    assert sum(p.numel() for p in rebuilt.parameters()) == saved["num_params"]
    trained = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    assert {k.removeprefix("model."): tuple(v.shape) for k, v in trained.items() if k.startswith("model.")} == {
        k: tuple(v.shape) for k, v in rebuilt.state_dict().items()}


@pytest.mark.slow  # subprocess CLI run
def test_cli_fast_dev_run(tmp_path):
    run_cli(["experiment=tiny", "trainer.fast_dev_run=true", "hydra.run.dir=fdr"], tmp_path)
    record = json.loads((tmp_path / "fdr" / "metrics.json").read_text())
    assert record["status"] == "ok" and record["global_step"] == 1


def test_last_checkpoint_follows_the_run_after_the_best_one(tmp_path):
    """val/iou falls after the first epoch: best stays at epoch 0, last.ckpt must still move on."""
    import lightning as L

    from lara.training.checkpoints import checkpoint_callbacks

    class Falling(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def training_step(self, batch, batch_idx):
            return (self.w - batch[0]).pow(2).mean()

        def validation_step(self, batch, batch_idx):
            self.log("val/iou", 1.0 / (self.current_epoch + 1))
            self.log(BEST_MONITOR, 1.0 / (self.current_epoch + 1))  # what the best checkpoint monitors

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.1)

    data = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 1)), batch_size=2)
    best, latest = checkpoint_callbacks(tmp_path)
    trainer = L.Trainer(max_epochs=3, callbacks=[best, latest], logger=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=str(tmp_path))
    trainer.fit(Falling(), train_dataloaders=data, val_dataloaders=data)
    assert torch.load(best.best_model_path, weights_only=True)["epoch"] == 0
    last = torch.load(tmp_path / "last.ckpt", weights_only=True)
    assert last["global_step"] == trainer.global_step == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best-epoch0-step2.ckpt", "last.ckpt"]
