"""The levers of the CPU recipe (issue 25): the output bias at the class prior, a schedule that holds
its learning rate before it decays, a lower learning rate for a pretrained encoder."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from lara.geometry import BevGrid
from lara.model.bev_cnn import BevDecoderCNN
from lara.training.module import BevSegmentationModule

GRID = BevGrid(-10.0, 10.0, -10.0, 10.0, 1.0)


def test_the_output_prior_makes_an_untrained_decoder_predict_the_class_share_everywhere():
    torch.manual_seed(0)
    cnn = BevDecoderCNN(in_channels=8, num_outputs=1, width=8, output_prior=0.03).eval()
    probs = torch.sigmoid(cnn(torch.randn(2, 8, 20, 20)))
    assert cnn.head[-1].bias.item() == pytest.approx(math.log(0.03 / 0.97))
    assert probs.min().item() > 0.025 and probs.max().item() < 0.035  # every cell, whatever its input
    default = torch.sigmoid(BevDecoderCNN(in_channels=8, width=8).eval()(torch.randn(2, 8, 20, 20)))
    assert default.max() - default.min() > 0.3  # He init: the start map is far from flat
    with pytest.raises(ValueError, match="output_prior must be a probability"):
        BevDecoderCNN(in_channels=8, width=8, output_prior=1.0)


class WithEncoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.encoder, self.head = nn.Linear(2, 2), nn.Linear(2, 1)


def module(**kwargs) -> BevSegmentationModule:
    m = BevSegmentationModule(model=WithEncoder(), tasks=("vehicle",), grid=GRID, lr=1e-3, weight_decay=0.0, **kwargs)
    m.trainer = type("FakeTrainer", (), {"estimated_stepping_batches": 1000, "current_epoch": 0})()
    return m


def test_hold_cosine_holds_the_rate_for_its_share_of_the_steps_then_decays_to_zero():
    [opt], [sched] = module(scheduler="hold_cosine", warmup_steps=10, hold_fraction=0.6).configure_optimizers()
    f = sched["scheduler"].lr_lambdas[0]
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)  # warm-up
    assert f(300) == f(600) == 1.0  # held to 60 % of 1,000 steps
    assert f(800) == pytest.approx(0.5) and f(1000) == pytest.approx(0.0)  # half-way down the cosine, then 0
    [opt], [sched] = module(scheduler="cosine", warmup_steps=0).configure_optimizers()
    assert sched["scheduler"].lr_lambdas[0](500) == pytest.approx(0.5)  # cosine: from step 0


def test_a_pretrained_encoder_gets_its_share_of_the_learning_rate():
    m = module(scheduler="constant", encoder_lr_scale=0.1)
    [opt], _ = m.configure_optimizers()
    lrs = {id(p): g["lr"] for g in opt.param_groups for p in g["params"]}
    assert all(lrs[id(p)] == pytest.approx(1e-4) for p in m.model.encoder.parameters())
    assert all(lrs[id(p)] == 1e-3 for p in m.model.head.parameters())
    assert sum(len(g["params"]) for g in opt.param_groups) == len(list(m.parameters()))
    [opt], _ = module(scheduler="constant").configure_optimizers()
    assert len(opt.param_groups) == 1


def test_hold_cosine_needs_its_share_and_the_levers_are_off_by_default():
    from helpers import compose
    from lara.config_checks import config_problems

    assert config_problems(compose(["scheduler.name=hold_cosine"])) == [
        "scheduler.hold_fraction=null: must be set with scheduler.name=hold_cosine (a share in [0, 1])"]
    assert config_problems(compose(["scheduler.name=hold_cosine", "scheduler.hold_fraction=0.6"])) == []
    cfg = compose([])
    assert (cfg.decoder.output_prior, cfg.optim.encoder_lr_scale, cfg.scheduler.hold_fraction) == (None, None, None)


@pytest.mark.parametrize("which", ["best", "last"])
def test_the_test_scores_the_chosen_checkpoints_averaged_weights_with_ema(which, tmp_path, monkeypatch):
    """Weight averaging (Lightning's EMAWeightAveraging, one command-line addition): the test split
    scores the `state_dict` of the checkpoint test_checkpoint names, which holds the averaged
    weights, on as many samples as data.num_test says, and the record names the file. Checkpoints
    written during fit keep the raw weights beside them (current_model_state), which Lightning's
    test(ckpt_path=...) would have loaded instead. At the end of fit Lightning copies the averaged
    weights into the model, so last.ckpt holds them in both places."""
    import json

    import lightning as L

    from helpers import hydra_job
    from lara.training.run import train

    seen = {}
    real_test = L.Trainer.test

    def spy(trainer, model, *args, **kwargs):
        out = real_test(trainer, model, *args, **kwargs)
        seen.update(weights={k: v.clone() for k, v in model.state_dict().items()},
                    samples=len(trainer.datamodule.dataset("test")))
        return out

    monkeypatch.setattr(L.Trainer, "test", spy)
    overrides = ["experiment=tiny", "trainer.max_steps=8", "trainer.max_epochs=2", "data.num_test=6",
                 f"test_checkpoint={which}",
                 "+callbacks.extra.ema._target_=lightning.pytorch.callbacks.EMAWeightAveraging",
                 "+callbacks.extra.ema.decay=0.5"]
    with hydra_job(overrides, tmp_path / "run") as cfg:
        train(cfg)
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert saved["status"] == "ok" and saved["global_step"] == 8
    assert saved["checkpoint_tested"] == saved[f"checkpoint_{which}"] and seen["samples"] == 6
    tested = torch.load(saved["checkpoint_tested"], weights_only=True)
    assert all(torch.equal(seen["weights"][k], v) for k, v in tested["state_dict"].items())  # the averaged weights
    best = torch.load(saved["checkpoint_best"], weights_only=True)  # written during fit: averaged and raw differ
    assert any(not torch.equal(best["current_model_state"][k], v)
               for k, v in best["state_dict"].items() if v.is_floating_point())


def test_test_checkpoint_is_best_or_last():
    from helpers import compose
    from lara.config_checks import config_problems

    assert config_problems(compose(["experiment=tiny", "test_checkpoint=final"])) == [
        "test_checkpoint='final': must be one of best, last"]


def test_compile_compiles_the_model_in_place_and_checkpoints_load_either_way():
    """compile=true: the built model is compiled (nn.Module.compile) and its state dict has the eager
    model's keys and values, so a checkpoint moves between the two; nothing is compiled until it runs."""
    from helpers import compose
    from lara.training.fit import build

    eager = build(compose(["experiment=tiny"]), {})[1].model
    compiled = build(compose(["experiment=tiny", "compile=true"]), {})[1].model
    assert compiled._compiled_call_impl is not None and eager._compiled_call_impl is None
    a, b = eager.state_dict(), compiled.state_dict()
    assert list(a) == list(b) and all(torch.equal(a[k], b[k]) for k in a)  # same seed, same weights


@pytest.mark.slow
def test_a_compiled_run_trains_and_its_checkpoint_loads_into_an_eager_model(tmp_path):
    """A few steps of experiment=tiny under compile=true, validation and test included (inductor on
    the CPU: forward, backward and the eval-mode forward each compile); its last checkpoint loads,
    strictly, into an eager model."""
    import json

    from helpers import compose, hydra_job
    from lara.training.fit import build
    from lara.training.run import train

    overrides = ["experiment=tiny", "compile=true", "trainer.max_steps=4", "trainer.max_epochs=2"]
    with hydra_job(overrides, tmp_path / "run") as cfg:
        train(cfg)
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert saved["status"] == "ok" and saved["global_step"] == 4 and saved["test"]["test/iou"] >= 0
    state = torch.load(saved["checkpoint_last"], weights_only=True)["state_dict"]
    eager = build(compose(["experiment=tiny"]), {})[1]
    eager.load_state_dict(state)  # strict: the compiled run's keys are the eager model's


@pytest.mark.slow
def test_a_compiled_models_gradients_are_the_eager_ones_up_to_float_order():
    """compile=true changes the order of float sums, not the maths: on experiment=tiny (its encoder's
    padding path included) the compiled logits and gradients are the eager model's to within a
    relative 1e-3 (measured at the paper's scale: 6e-5 and 8e-4, about what 1 thread instead of 2 gives,
    4e-5 and 5e-4)."""
    import copy

    import torch.nn.functional as F

    from helpers import compose
    from lara.training.fit import build

    dm, module = build(compose(["experiment=tiny"]), {})  # (its encoder has no stochastic depth: same maths)
    eager = module.model.train()
    compiled = copy.deepcopy(eager)
    compiled.compile()
    torch.manual_seed(0)
    cameras, (h, w) = dm.num_cameras, dm.image_size
    images = torch.rand(2, cameras, 3, h, w)
    intrinsics = torch.tensor([[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]]).expand(2, cameras, 3, 3)
    cam_to_ego = torch.eye(4).expand(2, cameras, 4, 4)
    target = (torch.rand(2, 1, *dm.grid.shape) > 0.9).float()

    def logits_and_grads(model):
        logits = model(images, intrinsics, cam_to_ego)
        F.binary_cross_entropy_with_logits(logits, target).backward()
        return logits.detach(), torch.cat([p.grad.flatten() for p in model.parameters()])

    (logits_e, grads_e), (logits_c, grads_c) = logits_and_grads(eager), logits_and_grads(compiled)
    relative = lambda a, b: ((a - b).norm() / a.norm()).item()
    assert relative(logits_e, logits_c) < 1e-3 and relative(grads_e, grads_c) < 1e-3
