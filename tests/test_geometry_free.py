"""The geometry-free trainability candidates (docs/trainability.md): each builds and learns a step,
latent competition normalises as slot attention does, the azimuth curriculum leaves no prior in
the final checkpoint, and the encoder pretraining is one cached command that the recipe loads."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys

import pytest
import torch
from omegaconf import OmegaConf

from helpers import REPO, TINY_PRETRAINING, compose
from lara.geometry import BevGrid
from lara.model.attention_layers import (CompetitionOverQueries, LogitScale, MultiHeadAttention, PerQueryTemperature,
                                        SoftmaxOverKeys, attention_weights, competitive_attention_weights)
from lara.model.lara import initial_latents
from lara.training.build import build_datamodule, build_model, build_module

CANDIDATES = ["azimuth_curriculum", "latent_competition", "orthogonal_temperature", "pretrained_encoder",
              "sharp_attention", "azimuth_curriculum_logit_scale"]


def run(script: str, args, cwd):
    env = {"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd), "WANDB_MODE": "disabled"}
    proc = subprocess.run([sys.executable, str(REPO / "src" / script), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{script} {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return proc


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    """Two calls of the tiny pretraining command: (overrides, path, first output, second output, mtime)."""
    root = tmp_path_factory.mktemp("pretrain")
    overrides = [*TINY_PRETRAINING, f"encoder_pretraining.cache_dir={root / 'encoders'}"]
    first = run("pretrain_encoder.py", [*overrides, "hydra.run.dir=first"], root).stdout
    files = sorted((root / "encoders").glob("*.pt"))
    assert len(files) == 1, files
    mtime = files[0].stat().st_mtime_ns
    second = run("pretrain_encoder.py", [*overrides, "hydra.run.dir=second"], root).stdout
    return overrides, files[0], first, second, mtime


def tiny_inputs(cfg, batch: int = 1):
    """Images, intrinsics and cam_to_ego of a tiny SimScenes test batch."""
    dm = build_datamodule(cfg)
    dm.setup("test")
    b = next(iter(dm.test_dataloader()))
    return dm, b["images"][:batch], b["intrinsics"][:batch], b["cam_to_ego"][:batch]


def tiny_model(cfg):
    h, w = cfg.data.image_size
    return build_model(cfg, num_cameras=6, grid=BevGrid.from_config(cfg.grid), num_outputs=1, image_size=(h, w))


# ---- every candidate --------------------------------------------------------------------------

@pytest.mark.parametrize("candidate", CANDIDATES)
def test_each_candidate_builds_and_takes_a_training_step(candidate, pretrained):
    overrides = pretrained[0] if candidate == "pretrained_encoder" else []
    cfg = compose(["experiment=tiny", f"trainability={candidate}", *overrides])
    torch.manual_seed(0)
    model = tiny_model(cfg)
    _, images, k, e = tiny_inputs(cfg, batch=2)
    logits = model(images, k, e)
    assert logits.shape == (2, 1, *BevGrid.from_config(cfg.grid).shape) and torch.isfinite(logits).all()
    logits.mean().backward()
    assert model.latents.grad is not None and model.latents.grad.abs().sum() > 0
    # What the candidate is: nothing else of the CPU default changes, and no bias at evaluation
    # unless it is faded out.
    assert cfg.latents.init_std == 1.0 and cfg.decoder.residual is False
    faded = candidate.startswith("azimuth_curriculum")
    assert cfg.azimuth_bias.kappa == (16.0 if faded else 0.0)
    assert (cfg.azimuth_bias.fade_steps > 0) == faded


def test_the_candidates_are_off_by_default():
    cfg = compose([])
    assert (cfg.latents.init, cfg.latents.compete, cfg.latents.temperature) == ("normal", False, False)
    # the default recipe (pretrained_residual) pretrains the encoder; no candidate fades a bias
    assert cfg.encoder_pretraining.task == "vehicle_masks" and cfg.azimuth_bias.fade_steps == 0
    model = tiny_model(compose(["experiment=tiny"]))
    assert isinstance(model.encoder_block.attn.weighting, SoftmaxOverKeys)
    assert cfg.latents.logit_scale is None and cfg.decoder.logit_scale is None
    assert len(model.encoder_block.attn.query_scales) == 0 and len(model.decoder_block.attn.query_scales) == 0


# ---- latent competition -----------------------------------------------------------------------

def test_competition_weights_by_hand():
    # 2 latents x 2 tokens, logits [[0, 0], [log 3, 0]] (q = k = 0, the logits as a bias).
    # Over the latents: token 0 -> [1/4, 3/4], token 1 -> [1/2, 1/2]; then each latent's
    # row renormalised over the tokens: [1/3, 2/3] and [3/5, 2/5].
    q, k = torch.zeros(1, 1, 2, 4, dtype=torch.float64), torch.zeros(1, 1, 2, 4, dtype=torch.float64)
    bias = torch.tensor([[0.0, 0.0], [math.log(3.0), 0.0]], dtype=torch.float64)
    w = competitive_attention_weights(q, k, bias, eps=0.0)[0, 0]
    torch.testing.assert_close(w, torch.tensor([[1 / 3, 2 / 3], [3 / 5, 2 / 5]], dtype=torch.float64))


def test_competition_normalises_over_the_latents_then_the_tokens():
    g = torch.Generator().manual_seed(0)
    q, k = torch.randn(2, 3, 5, 8, generator=g), torch.randn(2, 3, 7, 8, generator=g)
    w = competitive_attention_weights(q, k)  # [B, H, latents, tokens]
    torch.testing.assert_close(w.sum(-1), torch.ones(2, 3, 5))  # a weighted mean over tokens per latent
    # The softmax runs over the latent axis: a logit shift common to all latents for one token
    # changes nothing, while each latent's ordinary softmax over the tokens does change.
    shift = torch.randn(1, 1, 1, 7, generator=g) * 3
    torch.testing.assert_close(competitive_attention_weights(q, k, shift), w)
    assert not torch.allclose(attention_weights(q, k, shift), attention_weights(q, k))
    # A token whose logit is far higher for latent 0 than for the others goes to latent 0 alone.
    bias = torch.zeros(1, 1, 5, 7)
    bias[..., 0, 3] = 50.0
    w = competitive_attention_weights(q, k, bias)
    assert (w[:, :, 1:, 3] < 1e-6).all() and (w[:, :, 0, 3] > w[:, :, 0, :3].max(-1).values).all()


def test_the_models_input_attention_competes():
    cfg = compose(["experiment=tiny", "trainability=latent_competition"])
    model = tiny_model(cfg)
    _, images, k, e = tiny_inputs(cfg)
    logits, attention = model(images, k, e, return_attention=True)
    w = attention["input"]  # [B, H, N, C*h*w]
    assert w.shape[2] == cfg.latents.N
    torch.testing.assert_close(w.sum(-1), torch.ones(w.shape[:3]))
    # The weights returned are the ones the output is made of: the same logits without asking
    # (up to rounding: asked for, the decoder's attention is explicit instead of SDPA), and not
    # those of ordinary attention.
    torch.testing.assert_close(model(images, k, e), logits, atol=1e-3, rtol=1e-3)
    assert isinstance(model.encoder_block.attn.weighting, CompetitionOverQueries)
    model.encoder_block.attn.weighting = SoftmaxOverKeys()
    assert not torch.allclose(model(images, k, e), logits, atol=1e-2, rtol=1e-2)


# ---- orthogonal latents and per-latent temperature --------------------------------------------

@pytest.mark.parametrize("n, m", [(8, 32), (32, 8)])
def test_orthogonal_latents_have_the_rms_of_the_normal_init(n, m):
    torch.manual_seed(0)
    x = initial_latents(n, m, "orthogonal", 1.0)
    gram = x @ x.T if n <= m else x.T @ x  # rows orthogonal, or columns when N > M
    scale = gram.diagonal().mean()
    torch.testing.assert_close(gram, scale * torch.eye(min(n, m)), atol=1e-4 * scale.item(), rtol=0)
    assert x.pow(2).mean().sqrt().item() == pytest.approx(1.0, rel=1e-4)


def test_a_bad_latent_init_names_the_key_and_the_choices():
    with pytest.raises(ValueError, match=r"latent_init='uniform'.*normal.*orthogonal"):
        initial_latents(4, 4, "uniform", 1.0)  # the model names its argument
    with pytest.raises(ValueError, match=r"latents.init='uniform'.*normal.*orthogonal"):
        tiny_model(compose(["experiment=tiny", "latents.init=uniform"]))  # the builder names the config key


def test_the_temperature_of_a_latent_scales_its_logits():
    torch.manual_seed(0)
    plain = MultiHeadAttention(query_dim=8, context_dim=6, heads=2)
    temperature = PerQueryTemperature(3)
    tempered = MultiHeadAttention(query_dim=8, context_dim=6, heads=2, query_scales=[temperature])
    tempered.load_state_dict(plain.state_dict(), strict=False)
    assert temperature.log_temperature.shape == (3, 1) and (temperature.log_temperature == 0).all()  # 1 at init
    x, ctx = torch.randn(2, 3, 8), torch.randn(2, 5, 6)
    torch.testing.assert_close(tempered(x, ctx), plain(x, ctx))
    with torch.no_grad():
        temperature.log_temperature.fill_(math.log(2.0))
        plain.to_q.weight.mul_(2.0), plain.to_q.bias.mul_(2.0)  # doubled queries = doubled logits
    torch.testing.assert_close(tempered(x, ctx), plain(x, ctx))


# ---- sharp attention: a learned logit scale ---------------------------------------------------

def test_the_logit_scale_multiplies_every_logit_and_is_learned():
    torch.manual_seed(0)
    plain = MultiHeadAttention(query_dim=8, context_dim=6, heads=2)
    scale = LogitScale(4.0)
    scaled = MultiHeadAttention(query_dim=8, context_dim=6, heads=2, query_scales=[scale])
    scaled.load_state_dict(plain.state_dict(), strict=False)
    assert scale.log_logit_scale.exp().item() == pytest.approx(4.0)
    x, ctx = torch.randn(2, 3, 8), torch.randn(2, 5, 6)
    with torch.no_grad():
        plain.to_q.weight.mul_(4.0), plain.to_q.bias.mul_(4.0)  # 4x queries = 4x logits
    torch.testing.assert_close(scaled(x, ctx), plain(x, ctx))
    scaled(x, ctx).sum().backward()
    assert scale.log_logit_scale.grad is not None and scale.log_logit_scale.grad != 0
    with pytest.raises(ValueError, match="logit_scale must be > 0"):
        LogitScale(0.0)


def test_a_checkpoint_with_the_scales_old_parameter_names_loads_into_the_parts():
    torch.manual_seed(0)
    attn = MultiHeadAttention(query_dim=8, context_dim=6, heads=2, query_scales=[PerQueryTemperature(3), LogitScale(4.0)])
    with torch.no_grad():
        attn.query_scales[0].log_temperature.normal_(), attn.query_scales[1].log_logit_scale.fill_(0.5)
    state = attn.state_dict()
    # as saved before the scales were parts: MultiHeadAttention's own parameters
    old = {k.replace("query_scales.0.", "").replace("query_scales.1.", ""): v for k, v in state.items()}
    assert "log_temperature" in old and "log_logit_scale" in old
    fresh = MultiHeadAttention(query_dim=8, context_dim=6, heads=2, query_scales=[PerQueryTemperature(3), LogitScale(1.0)])
    fresh.load_state_dict(old)  # strict: every key found
    x, ctx = torch.randn(2, 3, 8), torch.randn(2, 5, 6)
    torch.testing.assert_close(fresh(x, ctx), attn(x, ctx), rtol=0, atol=0)


def test_sharp_attention_starts_sharper_than_the_default():
    """The recipe's point: at init the default attention is near-uniform, the scaled one is not."""
    def entropy_ratio(overrides):
        torch.manual_seed(0)
        cfg = compose(["experiment=tiny", *overrides])
        _, images, k, e = tiny_inputs(cfg)
        with torch.no_grad():
            _, att = tiny_model(cfg).eval()(images, k, e, return_attention=True)
        a = att["decoder"]  # [B, H, Xq*Yq, N]
        return float(-(a * a.clamp_min(1e-12).log()).sum(-1).mean() / math.log(a.shape[-1]))

    plain = entropy_ratio(["trainability=init_std"])
    sharp = entropy_ratio(["trainability=sharp_attention"])
    assert plain > 0.95 and sharp < plain - 0.1


@pytest.mark.parametrize("key", ["latents.logit_scale", "decoder.logit_scale"])
def test_a_bad_logit_scale_is_refused_naming_the_key(key):
    from lara.config_checks import config_problems

    problems = config_problems(compose([f"{key}=0"]))
    assert any(p.startswith(f"{key}=0: must be a finite number > 0, or null") for p in problems), problems


# ---- the azimuth curriculum leaves no prior -------------------------------------------------

def test_azimuth_curriculum_final_checkpoint_has_no_prior_and_ignores_extrinsics(tmp_path):
    # 4 steps with the bias faded over the first 2: the end of training is bias-free.
    run("train.py", ["experiment=tiny", "trainability=azimuth_curriculum", "azimuth_bias.fade_steps=2",
                     "trainer.val_check_interval=2", "input_emb=fourier", "run_test=false", "hydra.run.dir=run"],
        tmp_path)
    record = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert record["best"]["may_be_best"] and record["best"]["step"] > 2  # chosen after the fade only
    # no encoder file (random start), and the process's thread count (run() sets OMP_NUM_THREADS=1)
    assert record["encoder_weights"] is None and record["torch_threads"] == 1
    assert record["malloc"] == ("keep" if sys.platform.startswith("linux") else "system")  # malloc: auto
    history = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)["lara_history"]
    assert [(h["step"], h["may_be_best"]) for h in history] == [(2, False), (4, True)]  # step 2: bias at 0.5
    ckpts = sorted((tmp_path / "run" / "checkpoints").glob("*.ckpt"))
    assert {p.name.split("-")[0] for p in ckpts} == {"best", "last.ckpt"}, ckpts
    for path in ckpts:
        ckpt = torch.load(path, weights_only=True)
        assert ckpt["state_dict"]["model.azimuth_prior.scale"].item() == 0.0, path.name
        assert ckpt["state_dict"]["model.azimuth_prior.kappa"].item() == 16.0  # the bias exists, faded out
    ckpt = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
    cfg = OmegaConf.create(ckpt["lara_config"])
    dm, images, k, e = tiny_inputs(cfg)
    module = build_module(cfg, dm)
    module.load_state_dict(ckpt["state_dict"])
    model = module.model.eval()
    # Another rig: every camera yawed by its own angle and moved; a pixel-only embedding and no
    # prior must give the same output, bit for bit.
    g = torch.Generator().manual_seed(0)
    yaw = torch.rand(e.shape[1], generator=g) * 2 * math.pi
    rot = torch.zeros(e.shape[1], 4, 4)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = yaw.cos(), -yaw.sin(), yaw.sin(), yaw.cos()
    rot[:, 2, 2] = rot[:, 3, 3] = 1.0
    rot[:, :3, 3] = torch.randn(e.shape[1], 3, generator=g)
    other = rot @ e
    assert not torch.allclose(other, e)
    with torch.no_grad():
        out = model(images, k, e)
        assert torch.equal(model(images, k, other), out)
        # The test can fail: with the bias back on, the same change of extrinsics shows.
        model.azimuth_prior.set_scale(1.0)
        assert not torch.allclose(model(images, k, other), model(images, k, e))


# ---- encoder pretraining ------------------------------------------------------------------------

def test_pretraining_writes_its_checkpoint_once_and_reuses_it(pretrained):
    _, path, first, second, mtime = pretrained
    assert "pretrained in" in first and str(path) in first and "mask IoU" in first
    assert "found the cached encoder" in second and str(path) in second and "it took" in second
    assert path.stat().st_mtime_ns == mtime  # not rewritten
    assert path.with_suffix(".json").is_file()


def test_the_recipe_loads_the_pretrained_encoder(pretrained):
    overrides, path = pretrained[0], pretrained[1]
    saved = torch.load(path, weights_only=True)
    assert any(k.startswith("backbone.") for k in saved) and any(k.startswith("fuse.") for k in saved)
    model = tiny_model(compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides]))
    loaded = model.encoder.state_dict()
    assert loaded.keys() == saved.keys()
    for key, value in saved.items():
        assert torch.equal(loaded[key], value), key
    # A fresh encoder differs: the weights come from the file.
    fresh = tiny_model(compose(["experiment=tiny", "trainability=latent_competition"])).encoder.state_dict()
    assert not torch.equal(fresh["fuse.0.0.weight"], saved["fuse.0.0.weight"])


def test_a_runs_record_names_the_encoder_file_it_started_from(pretrained, tmp_path):
    """Two machines pretrain different bytes from the same settings: the record says which file, by
    its sha256, and how it was made; a run given encoder.checkpoint names that file the same way."""
    from lara.training.build import encoder_weights_file

    overrides, path = pretrained[0], pretrained[1]
    run("train.py", ["experiment=tiny", "trainability=pretrained_encoder", *overrides, "run_test=false",
                     "hydra.run.dir=run"], tmp_path)
    record = json.loads((tmp_path / "run" / "metrics.json").read_text())
    made = json.loads(path.with_suffix(".json").read_text())
    assert record["status"] == "ok"
    assert record["encoder_weights"] == {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                                         "eval_mask_iou": made["eval_mask_iou"], "threads": made["threads"]}
    own = tmp_path / "own.pt"
    own.write_bytes(path.read_bytes() + b"other bytes")
    cfg = compose(["experiment=tiny", f"encoder.checkpoint={own}"])
    assert encoder_weights_file(cfg) == {"path": str(own), "sha256": hashlib.sha256(own.read_bytes()).hexdigest()}
    assert encoder_weights_file(compose(["experiment=tiny"])) is None


def test_an_unfused_encoder_takes_the_backbone_of_its_fused_twins_checkpoint(pretrained):
    """model=cvt's unfused encoder: the same file as LaRa's (no second pretraining), its backbone part
    loaded; an unfused encoder whose fused twin does not exist is refused naming the key."""
    from hydra.utils import instantiate

    from lara.training.pretrain_encoder import checkpoint_path

    overrides, path = pretrained[0], pretrained[1]
    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides])
    unfused = {**OmegaConf.to_container(cfg.encoder, resolve=True), "fuse": False}
    assert checkpoint_path(unfused, cfg.encoder_pretraining) == path
    encoder = instantiate({**unfused, "checkpoint": str(path)})
    saved = torch.load(path, weights_only=True)
    assert encoder.state_dict() and all(k.startswith("backbone.") for k in encoder.state_dict())
    for key, value in encoder.state_dict().items():
        assert torch.equal(value, saved[key]), key
    with pytest.raises(ValueError, match=r"fused twin, which has no encoder.taps=\['a', 'b'\]; choose a trainability"):
        checkpoint_path({**unfused, "taps": ["a", "b"]}, cfg.encoder_pretraining)


def test_the_depth_pretraining_has_its_own_file_and_reports_its_depth_error(tmp_path):
    """encoder_pretraining=vehicle_masks_depth (at tiny sizes): a file of its own task name, a
    record with the held-out depth error, and an encoder a training run of the same choice loads."""
    overrides = ["encoder_pretraining=vehicle_masks_depth", *TINY_PRETRAINING,
                 f"encoder_pretraining.cache_dir={tmp_path / 'encoders'}"]
    out = run("pretrain_encoder.py", [*overrides, "hydra.run.dir=run"], tmp_path).stdout
    (path,) = (tmp_path / "encoders").glob("*.pt")
    assert "-vehicle_masks_depth-" in path.name and str(path) in out and "depth |log error|" in out
    record = json.loads(path.with_suffix(".json").read_text())
    assert record["settings"]["pretraining"]["depth_weight"] == 0.5
    assert math.isfinite(record["eval_depth_log_l1"]) and record["eval_depth_log_l1"] > 0
    model = tiny_model(compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides]))
    saved = torch.load(path, weights_only=True)
    assert all(torch.equal(model.encoder.state_dict()[k], v) for k, v in saved.items())


def test_the_depth_loss_is_the_log_error_over_pixels_that_show_a_surface():
    from lara.training.pretrain_encoder import DEPTH_RANGE, depth_l1, log_depth_target

    depth = torch.tensor([[[2.0, math.inf], [0.1, 500.0]]])  # a pixel, the sky, nearer and farther than the range
    target, valid = log_depth_target(depth)
    assert valid.tolist() == [[[True, False], [True, True]]]
    assert torch.allclose(target[valid], torch.log(torch.tensor([2.0, DEPTH_RANGE[0], DEPTH_RANGE[1]])))
    pred = torch.log(torch.tensor([[[4.0, 1.0], [DEPTH_RANGE[0], DEPTH_RANGE[1]]]]))
    assert depth_l1(pred, depth).item() == pytest.approx(math.log(2.0) / 3)  # the sky pixel counts nothing


@pytest.mark.parametrize("overrides, message", [
    (["encoder_pretraining.task=vehicle_masks_depth"],
     "encoder_pretraining.depth_weight=None: task=vehicle_masks_depth needs a weight > 0 for its depth loss"),
    (["encoder_pretraining=vehicle_masks_depth", "encoder_pretraining.depth_weight=0"],
     "encoder_pretraining.depth_weight=0: task=vehicle_masks_depth needs a weight > 0 for its depth loss"),
    (["encoder_pretraining.depth_weight=1.0"],
     "encoder_pretraining.depth_weight=1.0: only task=vehicle_masks_depth has a depth loss (task=vehicle_masks); "
     "set it to null or choose that task"),
])
def test_a_depth_weight_without_its_task_or_a_task_without_its_weight_is_refused(overrides, message, tmp_path):
    from lara.training.pretrain_encoder import checkpoint_path

    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides,
                   f"encoder_pretraining.cache_dir={tmp_path}"])
    with pytest.raises(ValueError) as e:
        checkpoint_path(cfg.encoder, cfg.encoder_pretraining)
    assert str(e.value) == message


def test_an_option_left_null_keeps_the_file_of_the_settings_before_it(tmp_path):
    """depth_weight came after the first pretrained files: null, it is not in the key, so the default
    recipe still finds the encoder it pretrained before (the same name from the same settings)."""
    from lara.training.pretrain_encoder import checkpoint_path

    cfg = compose(["trainability=pretrained_encoder", f"encoder_pretraining.cache_dir={tmp_path}"])
    settings = OmegaConf.to_container(cfg.encoder_pretraining, resolve=True)
    assert settings.pop("depth_weight") is None
    assert checkpoint_path(cfg.encoder, cfg.encoder_pretraining) == checkpoint_path(cfg.encoder, settings)
    assert checkpoint_path(cfg.encoder, cfg.encoder_pretraining).name == "mobilenetv3_small_100-vehicle_masks-f3f63bf00a49bf99.pt"


def test_a_run_whose_encoder_is_not_cached_pretrains_it_first(pretrained, tmp_path, caplog):
    """Other settings (3 steps instead of 2) into an empty cache: building the model pretrains
    them, says so, and loads what it wrote; a second build finds the file and trains nothing, and
    from the same seed builds the same model (the pretraining leaves the caller's RNG as it was)."""
    overrides = [o for o in pretrained[0] if not o.startswith(("encoder_pretraining.steps=",
                                                              "encoder_pretraining.cache_dir="))]
    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides, "encoder_pretraining.steps=3",
                   f"encoder_pretraining.cache_dir={tmp_path}"])
    with caplog.at_level("INFO", logger="lara.training.pretrain_encoder"):
        torch.manual_seed(5)
        model = tiny_model(cfg)
    files = sorted(tmp_path.glob("*.pt"))
    assert len(files) == 1 and files[0] != pretrained[1], files
    assert "no pretrained encoder at" in caplog.text and "pretraining it now" in caplog.text
    assert json.loads(files[0].with_suffix(".json").read_text())["settings"]["pretraining"]["steps"] == 3
    saved = torch.load(files[0], weights_only=True)
    assert all(torch.equal(model.encoder.state_dict()[k], v) for k, v in saved.items())
    mtime = files[0].stat().st_mtime_ns
    caplog.clear()
    torch.manual_seed(5)
    again = tiny_model(cfg)
    assert files[0].stat().st_mtime_ns == mtime and "pretraining it now" not in caplog.text
    first, second = model.state_dict(), again.state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)
    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *pretrained[0], "encoder.checkpoint=/x.pt"])
    with pytest.raises(ValueError, match=r"encoder.checkpoint=/x.pt.*set encoder.checkpoint=null"):
        tiny_model(cfg)


def test_a_model_its_constructor_refuses_is_refused_before_the_pretraining(pretrained, tmp_path, monkeypatch):
    """An empty cache and a config only the model's constructor checks (decoder.heads=3 against a
    query width of 32): the error names the key at once, nothing is pretrained or written, and the
    caller's RNG is as it was."""
    from lara.training import pretrain_encoder

    def must_not_pretrain(*args, **kwargs):
        raise AssertionError("pretrained before the model's checks")

    monkeypatch.setattr(pretrain_encoder, "pretrain_encoder", must_not_pretrain)
    overrides = [o for o in pretrained[0] if not o.startswith("encoder_pretraining.cache_dir=")]
    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides, "decoder.heads=3",
                   f"encoder_pretraining.cache_dir={tmp_path}"])
    torch.manual_seed(5)
    with pytest.raises(ValueError, match=r"decoder\.heads=3 does not divide decoder\.query_dim=32"):
        tiny_model(cfg)
    assert list(tmp_path.iterdir()) == []
    after = torch.rand(3)
    torch.manual_seed(5)
    assert torch.equal(after, torch.rand(3))


def test_a_second_process_waits_for_the_pretraining_under_way_and_reuses_it(pretrained, tmp_path):
    """Two processes that need one encoder (DDP ranks, parallel sweep points) pretrain it once: while
    the lock is held, a second pretrain_encoder waits; it then finds the checkpoint the holder wrote
    (here: the test, which copies the fixture's file in) and does not train its own."""
    import fcntl
    import shutil

    from lara.training.pretrain_encoder import checkpoint_path

    overrides = [o for o in pretrained[0] if not o.startswith("encoder_pretraining.cache_dir=")]
    cfg = compose(["experiment=tiny", "trainability=pretrained_encoder", *overrides,
                   f"encoder_pretraining.cache_dir={tmp_path}"])
    target = checkpoint_path(cfg.encoder, cfg.encoder_pretraining)
    assert target.name == pretrained[1].name  # same settings, another cache
    script = (
        "import json, logging, sys; logging.basicConfig(level=logging.INFO, stream=sys.stderr)\n"
        "from lara.training.pretrain_encoder import pretrain_encoder\n"
        "e, p = json.loads(sys.argv[1]), json.loads(sys.argv[2])\n"
        "print(json.dumps({'reused': pretrain_encoder(e, p)['reused']}))\n"
    )
    args = [json.dumps(OmegaConf.to_container(cfg[k], resolve=True)) for k in ("encoder", "encoder_pretraining")]
    with open(target.with_name(f"{target.name}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.Popen([sys.executable, "-c", script, *args], cwd=tmp_path, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO / "src")})
        waited = []
        for line in proc.stderr:  # blocks until the child logs; it exits (EOF) if it does not wait
            waited.append(line)
            if "waiting for it" in line:
                break
        assert any("waiting for it" in line for line in waited), "".join(waited)[-3000:]
        shutil.copy(pretrained[1].with_suffix(".json"), target.with_suffix(".json"))
        shutil.copy(pretrained[1], target)
        mtime = target.stat().st_mtime_ns
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert json.loads(out.strip().splitlines()[-1]) == {"reused": True}
    assert target.stat().st_mtime_ns == mtime  # not retrained over


# ---- the named recipe -------------------------------------------------------------------------

def test_the_residual_recipe_is_the_measured_command():
    """trainability=pretrained_residual is the command docs/trainability.md measured, key for key."""
    from lara.records import flat_config

    named = compose(["trainability=pretrained_residual"])
    spelled = compose(["trainability=pretrained_encoder", "optim.lr=1e-3", "decoder.residual=true"])
    assert flat_config(OmegaConf.to_container(named)) == flat_config(OmegaConf.to_container(spelled))
    assert (named.optim.lr, named.decoder.residual, named.latents.init_std) == (1e-3, True, 1.0)
    assert named.azimuth_bias.kappa == 0 and named.encoder_pretraining.task == "vehicle_masks"
    # the user's word on a key still wins over the recipe's
    assert compose(["trainability=pretrained_residual", "optim.lr=5e-4"]).optim.lr == 5e-4


def test_the_depth_pretrained_recipe_is_the_measured_command():
    """trainability=pretrained_depth_residual is the recipe with encoder_pretraining=vehicle_masks_depth, the
    command docs/trainability.md measured, key for key; a pretraining chosen on the command line wins."""
    from lara.records import flat_config

    named = compose(["trainability=pretrained_depth_residual"])
    spelled = compose(["trainability=pretrained_residual", "encoder_pretraining=vehicle_masks_depth"])
    assert flat_config(OmegaConf.to_container(named)) == flat_config(OmegaConf.to_container(spelled))
    pretraining = named.encoder_pretraining
    assert (pretraining.task, pretraining.num_samples, pretraining.steps, pretraining.depth_weight) == (
        "vehicle_masks_depth", 2000, 3000, 0.5)
    assert (named.optim.lr, named.decoder.residual, named.latents.init_std, named.azimuth_bias.kappa) == (1e-3, True, 1.0, 0)
    chosen = compose(["trainability=pretrained_depth_residual", "encoder_pretraining=vehicle_masks"])
    assert (chosen.encoder_pretraining.task, chosen.encoder_pretraining.steps) == ("vehicle_masks", 1500)


@pytest.mark.parametrize("input_emb", ["rays", "fourier"])
def test_the_default_run_is_the_recipe_sweeps_point(input_emb):
    """`python src/train.py [input_emb=fourier]` is the recipe's Table 2 left point of seed 0 key for key,
    so the numbers the README quotes for the default run are that sweep's records."""
    from helpers import compose_train
    from lara.records import result_config

    default = result_config(compose_train([] if input_emb == "rays" else [f"input_emb={input_emb}"]))
    point = result_config(compose_train(["sweep=input_embeddings_pretrained_residual_cpu", f"input_emb={input_emb}",
                                         "seed=0"]))
    assert default == point
    assert default["azimuth_bias.kappa"] == 0 and default["decoder.residual"] is True
    assert default["encoder_pretraining.task"] == "vehicle_masks"


@pytest.mark.parametrize("input_emb, blind", [("fourier", True), ("rays", False)])
def test_the_residual_recipe_takes_calibration_only_through_the_embedding(input_emb, blind, pretrained):
    """With pixel Fourier features a wrong rig changes nothing; with rays it does (the no-leak check)."""
    from helpers.calibration import outputs_with_right_and_wrong_calibration

    cfg = compose(["experiment=tiny", "trainability=pretrained_residual", f"input_emb={input_emb}", *pretrained[0]])
    assert cfg.decoder.residual is True
    torch.manual_seed(0)
    model = tiny_model(cfg).eval()
    right, wrong = outputs_with_right_and_wrong_calibration(model, tuple(cfg.data.image_size))
    if blind:
        assert torch.equal(right, wrong)
    else:
        assert (right - wrong).abs().max() > 1e-4


def test_the_untrained_attention_study_starts_from_the_pretrained_encoder(pretrained, tmp_path, monkeypatch):
    """Step 0 of a trainability=pretrained_residual run is its pretrained encoder, not a random one."""
    from lara.evaluation.attention_study import load_attention_model
    from lara.training.run import train

    cfg = compose(["experiment=tiny", "trainability=pretrained_residual", *pretrained[0], "run_test=false",
                   "trainer.max_steps=2", "data.num_train=4", "data.num_val=2"])
    monkeypatch.chdir(tmp_path)  # outside Hydra, the run writes into the working directory
    assert train(cfg).status == "ok"
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    saved = torch.load(pretrained[1], weights_only=True)
    initial = load_attention_model(ckpt, weights="initial")[-1].encoder.state_dict()
    trained = load_attention_model(ckpt)[-1].encoder.state_dict()
    for key, value in saved.items():
        assert torch.equal(initial[key], value), key
    assert any(not torch.equal(trained[k], v) for k, v in saved.items())  # two steps moved the encoder
