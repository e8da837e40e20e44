"""Rig changes at evaluation time: PerturbedRig, split-aware rendering, evaluate_checkpoint and
the rig-transfer table over a (tiny) sweep."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from lightning.pytorch.trainer.states import TrainerFn

from helpers import compose, run_cli
from lara.data.batch import NUSCENES_CAMERAS
from lara.evaluation import evaluate_checkpoint as eval_checkpoint
from lara.evaluation import rig_transfer_runs as rig_transfer
from lara.evaluation.rig_changes import Condition, PerturbedRig, kept_camera_indices, parse_conditions
from lara.training.build import build_datamodule


class FakeDataset(torch.utils.data.Dataset):
    def __init__(self, n=3):
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        c2e = torch.eye(4).repeat(6, 1, 1)
        c2e[:, :3, 3] = torch.arange(6.0)[:, None]  # camera c sits at (c, c, c)
        return {
            "images": torch.arange(6.0).view(6, 1, 1, 1).expand(6, 3, 2, 2).clone(),
            "intrinsics": torch.eye(3).repeat(6, 1, 1),
            "cam_to_ego": c2e,
            "bev": torch.full((1, 4, 4), float(i)),
        }


def test_perturbed_rig_drops_cameras_and_keeps_labels():
    ds = PerturbedRig(FakeDataset(), NUSCENES_CAMERAS, drop=["CAM_BACK"])
    s = ds[1]
    kept = [c for c in NUSCENES_CAMERAS if c != "CAM_BACK"]
    assert ds.cameras == tuple(kept)
    assert s["images"].shape[0] == 5 and s["intrinsics"].shape[0] == 5 and s["cam_to_ego"].shape[0] == 5
    # the images of the kept cameras, in rig order (image c is filled with the value c)
    assert s["images"][:, 0, 0, 0].tolist() == [float(NUSCENES_CAMERAS.index(c)) for c in kept]
    assert torch.equal(s["bev"], FakeDataset()[1]["bev"])


def test_perturbed_rig_noise_rotates_calibration_only():
    clean = FakeDataset()[0]["cam_to_ego"]
    a = PerturbedRig(FakeDataset(), NUSCENES_CAMERAS, noise_deg=2.0, seed=0)[0]["cam_to_ego"]
    again = PerturbedRig(FakeDataset(), NUSCENES_CAMERAS, noise_deg=2.0, seed=0)[0]["cam_to_ego"]
    other = PerturbedRig(FakeDataset(), NUSCENES_CAMERAS, noise_deg=2.0, seed=1)[0]["cam_to_ego"]
    assert torch.equal(a, again) and not torch.equal(a, other)  # fixed per (seed, sample)
    assert torch.equal(a[:, :3, 3], clean[:, :3, 3])  # positions unchanged
    rot = a[:, :3, :3]
    assert torch.allclose(rot @ rot.transpose(1, 2), torch.eye(3).expand(6, 3, 3), atol=1e-5)
    angles = torch.rad2deg(torch.arccos(((rot.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)))
    # three independent N(0, 2 deg) angles: the combined rotation is a few degrees, never zero
    assert (angles > 0.05).all() and (angles < 20).all()
    assert torch.equal(PerturbedRig(FakeDataset(), NUSCENES_CAMERAS)[0]["cam_to_ego"], clean)


def test_rig_change_arguments_are_checked():
    assert kept_camera_indices(NUSCENES_CAMERAS, ["CAM_FRONT"]) == [0, 2, 3, 4, 5]
    with pytest.raises(ValueError, match="CAM_NOPE"):
        kept_camera_indices(NUSCENES_CAMERAS, ["CAM_NOPE"])
    with pytest.raises(ValueError, match="every camera"):
        kept_camera_indices(NUSCENES_CAMERAS, list(NUSCENES_CAMERAS))
    with pytest.raises(ValueError, match="extrinsic_noise_deg"):
        kept_camera_indices(NUSCENES_CAMERAS, [], -1.0)


def test_prepare_data_renders_only_the_splits_the_trainer_call_reads(tmp_path):
    cfg = compose(["experiment=tiny", f"data.cache_dir={tmp_path}"])
    dm = build_datamodule(cfg)
    dm.trainer = SimpleNamespace(state=SimpleNamespace(fn=TrainerFn.TESTING))
    dm.prepare_data()
    assert sorted(p.name.split("-")[0] for p in tmp_path.glob("*.npz")) == ["test"]
    dm.trainer.state.fn = TrainerFn.FITTING
    dm.prepare_data()
    assert sorted(p.name.split("-")[0] for p in tmp_path.glob("*.npz")) == ["test", "train", "val"]
    dm.trainer = None  # a direct call renders every split
    for p in tmp_path.glob("*.npz"):
        p.unlink()
    dm.prepare_data()
    assert len(list(tmp_path.glob("*.npz"))) == 3


def test_parse_conditions_names_bad_keys():
    (c,) = parse_conditions({"up": {"data": {"rig": "raised"}, "about": "x"}})
    assert c == Condition("up", "x", {"rig": "raised"}, (), 0.0)
    with pytest.raises(ValueError, match="conditions.up: unknown key.*'rigg'"):
        parse_conditions({"up": {"rigg": "raised"}})
    with pytest.raises(ValueError, match="empty"):
        parse_conditions({})
    with pytest.raises(ValueError, match="extrinsic_noise_deg"):
        parse_conditions({"n": {"extrinsic_noise_deg": -2}})


def test_conditions_are_added_and_removed_from_the_command_line():
    from omegaconf import OmegaConf

    cfg = compose(["sweep_dir=x", "~conditions.raised", "+conditions.noise_5deg={extrinsic_noise_deg: 5.0}"],
                  config_name="rig_transfer")
    conditions = parse_conditions(OmegaConf.to_container(cfg.conditions, resolve=True))
    assert [c.name for c in conditions] == ["nominal", "shifted", "calib_noise_2deg", "no_cam_back", "noise_5deg"]
    assert conditions[-1].extrinsic_noise_deg == 5.0 and conditions[1].data == {"rig": "shifted"}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """Two finished tiny runs: rays (takes any camera count) and cam_idx (tied to 6 cameras)."""
    root = tmp_path_factory.mktemp("rig")
    run_cli(["-m", "experiment=tiny", "input_emb=rays,cam_idx", "hydra.sweep.dir=sw"], root)
    return root


def run_record(root, input_emb: str) -> dict:
    for path in (root / "sw").glob("*/metrics.json"):
        record = json.loads(path.read_text())
        if f"input_emb={input_emb}" in record["overrides"]:
            return record
    raise AssertionError(f"no input_emb={input_emb} run under {root / 'sw'}")


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_rig_transfer_table_over_a_sweep(tiny_sweep):
    root = tiny_sweep
    run_cli(["sweep_dir=sw", "progress=false", "docs_dir=docs"], root, script="rig_transfer.py")
    out = root / "sw" / "rig_transfer"
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 2 * 5  # 2 runs x the 5 default conditions
    assert all(e["wall_time_s"] > 0 for e in results.values())
    page = (root / "docs" / "sw_rig_transfer.md").read_text()
    assert "- Command: `python src/rig_transfer.py sweep_dir=sw progress=false docs_dir=docs`" in page
    assert "summed over 10 evaluations" in page and page.endswith((out / "rig_transfer.md").read_text())
    by = {(e["overrides"]["input_emb"], e["condition"]["name"]): e for e in results.values()}
    for emb in ("rays", "cam_idx"):
        # the nominal evaluation repeats the run's own test of its best checkpoint
        run = run_record(root, emb)
        assert by[(emb, "nominal")]["status"] == "ok"
        assert math.isclose(by[(emb, "nominal")]["iou"], run["test"]["test/iou"], abs_tol=1e-6)
        for cond in ("shifted", "raised", "calib_noise_2deg"):
            assert by[(emb, cond)]["status"] == "ok", by[(emb, cond)].get("reason")
    assert by[("rays", "no_cam_back")]["status"] == "ok"
    assert by[("cam_idx", "no_cam_back")]["status"] == "n/a"
    assert "built for num_cameras=6" in by[("cam_idx", "no_cam_back")]["reason"]

    md = (out / "rig_transfer.md").read_text()
    table = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
             for line in md.splitlines() if line.startswith("| rays |") or line.startswith("| cam_idx |")}
    assert table["cam_idx"][-1] == "n/a" and table["rays"][-1] != "n/a"
    assert "Change from `nominal`" in md and "### Not evaluated" in md
    assert (out / "rig_transfer.csv").read_text().count("\n") == 1 + 2 * 5
    assert (out / "rig_transfer.png").stat().st_size > 0
    assert not (out / ".hydra").exists()  # src/report.py must not see a sweep point here


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_rig_transfer_resumes_and_re_evaluates_a_changed_condition(tiny_sweep, tmp_path, monkeypatch):
    calls = []

    def fake_evaluate(ckpt, **kwargs):
        calls.append(kwargs["extrinsic_noise_deg"])
        if kwargs["extrinsic_noise_deg"] == 9.0:
            raise RuntimeError("boom")
        return {"test/iou": 0.5}

    monkeypatch.setattr(rig_transfer, "evaluate_checkpoint", fake_evaluate)
    trainer_cfg = compose(["experiment=tiny"]).trainer

    def evaluate(noise):
        conditions = parse_conditions({"nominal": {}, "noisy": {"extrinsic_noise_deg": noise}})
        return rig_transfer.evaluate_all(tiny_sweep / "sw", conditions, trainer_cfg=trainer_cfg, out_dir=tmp_path,
                                         progress=False)

    evaluate(2.0)
    assert sorted(calls) == [0.0, 0.0, 2.0, 2.0]  # 2 runs x 2 conditions
    calls.clear()
    evaluate(2.0)
    assert calls == []  # finished, same checkpoint and condition: not evaluated again
    results = evaluate(3.0)
    assert calls == [3.0, 3.0]  # only the changed condition, once per run
    assert sum(e["condition"]["extrinsic_noise_deg"] == 3.0 for e in results.values()) == 2
    calls.clear()
    results = evaluate(9.0)  # a failing evaluation is recorded and the others go on
    failed = [e for e in results.values() if e["status"] == "failed"]
    assert len(failed) == 2 and all("RuntimeError: boom" in e["reason"] for e in failed)
    calls.clear()
    evaluate(9.0)
    assert calls == [9.0, 9.0]  # failed evaluations are retried


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_evaluate_checkpoint_changes_only_the_named_data_keys(tiny_sweep, monkeypatch):
    ckpt = run_record(tiny_sweep, "rays")["checkpoint_best"]
    seen = {}
    real = eval_checkpoint.build_datamodule

    def spy(cfg):
        seen.update(rig=cfg.data.rig, image_size=list(cfg.data.image_size))
        return real(cfg)

    monkeypatch.setattr(eval_checkpoint, "build_datamodule", spy)
    trainer_cfg = compose(["experiment=tiny"]).trainer
    values = eval_checkpoint.evaluate_checkpoint(ckpt, trainer_cfg=trainer_cfg, data_updates={"rig": "raised"}, quiet=True)
    assert seen == {"rig": "raised", "image_size": [32, 64]}  # the run's own image size is kept
    assert 0.0 <= values["test/iou"] <= 1.0 and np.isfinite(values["test/iou"])
    with pytest.raises(ValueError, match="'rigg'.*not in the checkpoint's data config"):
        eval_checkpoint.evaluate_checkpoint(ckpt, trainer_cfg=trainer_cfg, data_updates={"rigg": "raised"}, quiet=True)


def test_a_run_that_learnt_nothing_is_left_out_of_the_changes(tmp_path):
    """A model at 0 IoU on the training rig cannot lose anything: its zero changes would pull the
    mean change towards 0, so it is named under the change table instead of counted in it."""
    from lara.analysis.rig_transfer_tables import to_markdown, write_csv

    conditions = parse_conditions({"nominal": {}, "raised": {"data": {"rig": "raised"}}})
    ious = {("rays", 0, "nominal"): 0.20, ("rays", 0, "raised"): 0.15, ("rays", 1, "nominal"): 0.0,
            ("rays", 1, "raised"): 0.0, ("petr", 0, "nominal"): 0.30, ("petr", 0, "raised"): 0.20}
    results = {
        f"{emb}-{seed}-{name}": {"run": f"{emb}{seed}", "overrides": {"input_emb": emb, "seed": str(seed)},
                                 "seed": seed, "condition": {"name": name}, "status": "ok", "iou": iou}
        for (emb, seed, name), iou in ious.items()
    }
    text = to_markdown(results, conditions, "t", "test", min_reference_iou=0.01)
    assert "| rays | 10.0 ± 14.1 | 7.5 ± 10.6 |" in text  # both seeds in the IoU table
    assert "| rays | -5.0 |" in text  # only seed 0 in the changes
    assert "Left out of the changes, their `nominal` IoU below 1 % (nothing learnt to lose): rays, seed 1: 0.0 %." in text
    counted = to_markdown(results, conditions, "t", "test")  # the threshold off: both counted
    assert "| rays | -2.5 ± 3.5 |" in counted and "Left out" not in counted
    rows = (write_csv(results, conditions, tmp_path / "t.csv", min_reference_iou=0.01)).read_text().splitlines()
    assert "rays,raised,7.500,10.607,-5.000,,2,0" in rows
