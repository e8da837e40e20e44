"""experiment=paper_* trains the paper's recipe, or says where it does not (issue 12)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from helpers import CONF, REPO, compose
from lara.geometry import BevGrid
from lara.recipe import PAPER_EXPERIMENTS, recipe_differences
from lara.training.total_batch import accumulate_grad_batches, accumulation, count_devices

PAPER = [e for e in PAPER_EXPERIMENTS if e.startswith("paper_")] + ["nuscenes_drivable"]
WAYS = {"alone": [], "ddp4": ["trainer=ddp", "trainer.devices=4"], "slurm": ["launcher=slurm"]}


def compose_resolved(overrides):
    """A config as the job sees it, ${hydra:...} interpolations (launcher=slurm) included."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose(config_name="train", overrides=list(overrides), return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    try:
        with open_dict(cfg):
            del cfg["hydra"]
        OmegaConf.resolve(cfg)
    finally:
        HydraConfig.instance().cfg = None  # later tests run outside any Hydra job
    return cfg


@pytest.mark.parametrize("way", sorted(WAYS))
@pytest.mark.parametrize("experiment", PAPER)
def test_paper_experiments_total_batch_8_fp32_lss_and_no_trainability_option(experiment, way):
    cfg = compose_resolved([f"experiment={experiment}", "data.dataroot=/nonexistent", *WAYS[way]])
    devices = {"alone": 1, "ddp4": 4, "slurm": 4}[way]
    accumulate = accumulate_grad_batches(cfg)
    assert cfg.data.batch_size * devices * (cfg.trainer.num_nodes if way == "slurm" else 1) * accumulate == 8
    assert (cfg.data.total_batch, accumulate) == (8, {1: 4, 4: 1}[devices])
    assert cfg.matmul_precision == "highest" and cfg.trainer.precision == 32
    assert cfg.data.box_raster == "lss"
    assert cfg.trainer.sync_batchnorm is True  # (official code: SyncBatchNorm over its 4 GPUs)
    assert (cfg.latents.init_std, cfg.decoder.residual, cfg.azimuth_bias.kappa) == (0.02, False, 0.0)
    assert (cfg.azimuth_bias.learned, cfg.azimuth_bias.fade_steps) == (False, 0)
    assert recipe_differences(cfg, experiment) == {}


def test_nuscenes_defaults_to_the_official_box_rule_and_simscenes_keeps_the_centre_rule():
    assert compose(["data=nuscenes", "data.dataroot=/x"]).data.box_raster == "lss"
    assert compose([]).data.box_raster == "centre"
    assert compose([]).data.get("total_batch") is None


def test_drivable_experiment_divides_the_learning_rate_by_10_after_15_epochs():
    from lara.training.module import BevSegmentationModule

    cfg = compose(["experiment=nuscenes_drivable", "data.dataroot=/x"])
    assert (cfg.scheduler.name, cfg.scheduler.step_size_epochs, cfg.scheduler.gamma) == ("step", 15, 0.1)
    module = BevSegmentationModule(model=torch.nn.Linear(2, 2), tasks=("drivable",), grid=BevGrid.from_config(cfg.grid),
                                   scheduler="step", warmup_steps=0, step_size_epochs=15, gamma=0.1, lr=5e-4,
                                   weight_decay=0.0, pos_weight=2.13, distance_bands=[(0, 50)])
    trainer = type("FakeTrainer", (), {"estimated_stepping_batches": 100, "current_epoch": 0})()
    module.trainer = trainer
    [opt], [sched] = module.configure_optimizers()
    lrs = {}
    for epoch in (0, 14, 15, 29):
        trainer.current_epoch = epoch
        lrs[epoch] = sched["scheduler"].lr_lambdas[0](0) * 5e-4
    assert lrs[0] == lrs[14] == pytest.approx(5e-4) and lrs[15] == lrs[29] == pytest.approx(5e-5)


# ----------------------------------------------------------------------------- total batch


def test_total_batch_uses_the_configured_device_count_and_accumulates():
    assert count_devices(4, "gpu") == 4  # an int is taken as given, whatever is visible
    assert count_devices("0,1", "gpu") == 2 and count_devices([0, 1, 2], "gpu") == 3
    assert count_devices("auto", "cpu") == 1
    assert count_devices("auto", "gpu") == torch.cuda.device_count()
    assert [accumulation(8, 2, d) for d in (1, 2, 4)] == [4, 2, 1]
    assert accumulation(8, 2, 2, num_nodes=2) == 1 and accumulation(None, 2, 3) == 1


def test_unreachable_total_batch_is_refused_naming_the_three_numbers():
    with pytest.raises(ValueError, match=r"data.total_batch=8 cannot be reached: data.batch_size=2 x 3 devices"):
        accumulation(8, 2, 3)
    cfg = compose(["experiment=paper_setting2_vis0", "data.dataroot=/x", "trainer=ddp", "trainer.devices=8"])
    with pytest.raises(ValueError, match=r"total_batch=8 .*batch_size=2 x 8 devices x 1 nodes = 16"):
        accumulate_grad_batches(cfg)


def test_paper_scale_sweeps_inherit_total_batch_8():
    for path in sorted((REPO / "sweeps").glob("*.yaml")):
        if path.stem.endswith("_cpu"):
            continue
        params = OmegaConf.load(path).hydra.sweeper.params
        first = [f"{k}={str(v).split(',')[0]}" for k, v in params.items()]
        cfg = compose([f"sweep={path.stem}", *first, "data.dataroot=/x"])
        assert cfg.data.total_batch == 8 and accumulate_grad_batches(cfg) * cfg.data.batch_size == 8, path.name


# ----------------------------------------------------------------------------- the user's choices


def test_a_command_line_choice_wins_over_the_experiment_and_is_reported():
    cfg = compose(["trainability=azimuth", "experiment=paper_setting2_vis0", "data.dataroot=/x"])
    assert cfg.azimuth_bias.kappa == 16.0  # honoured, not silently dropped
    assert recipe_differences(cfg, "paper_setting2_vis0") == {"azimuth_bias.kappa": {"recipe": 0.0, "run": 16.0}}
    cfg = compose(["experiment=paper_setting1_vis40", "latents.N=64", "data.box_raster=centre", "data.dataroot=/x"])
    assert recipe_differences(cfg, "paper_setting1_vis40") == {
        "data.box_raster": {"recipe": "lss", "run": "centre"},
        "latents.N": {"recipe": 256, "run": 64},
    }
    assert recipe_differences(compose([]), None) is None  # the CPU demo has no paper recipe


def test_a_changed_recipe_is_printed(caplog):
    cfg = compose(["experiment=paper_setting2_vis0", "trainability=all", "data.dataroot=/x"])
    with caplog.at_level("WARNING", logger="lara.recipe"):
        diff = recipe_differences(cfg, "paper_setting2_vis0")
    assert sorted(diff) == ["azimuth_bias.kappa", "decoder.residual", "latents.init_std"]
    assert "the recipe is no longer the paper's: azimuth_bias.kappa=16.0 (paper recipe: 0.0)" in caplog.text


def test_metrics_json_records_the_total_batch_the_trainer_steps_on(in_tmp):
    from lara.training.run import train

    cfg = compose(["experiment=tiny", "trainer.max_steps=1", "scheduler.warmup_steps=0", "run_test=false",
                   "data.total_batch=4"])
    record = train(cfg)
    saved = json.loads((in_tmp / "metrics.json").read_text())
    assert record.status == "ok" and saved["total_batch"] == 4
    assert saved["batchnorm_samples"] == 2  # accumulation reaches 4 for the gradient, not for batch norm
    assert saved["recipe_differences"] is None  # train(cfg) outside a Hydra job knows of no experiment choice
    assert saved["global_step"] == 1  # one optimizer step = 2 batches of 2


def test_wrong_box_raster_is_refused_naming_key_value_and_choices(tmp_path):
    from lara.data.simscenes import SimScenesDataModule
    from lara.training.build import build_datamodule

    from hydra.errors import InstantiationException

    cfg = compose(["experiment=tiny", "data.box_raster=fillpoly"])
    with pytest.raises(InstantiationException, match=re.escape("data.box_raster='fillpoly'") + r".*\['lss', 'centre'\]"):
        build_datamodule(cfg)
    cfg = compose(["data=nuscenes", f"data.dataroot={tmp_path}", "data.box_raster=fillpoly"])
    with pytest.raises(InstantiationException, match=re.escape("data.box_raster='fillpoly'")):
        build_datamodule(cfg)
    assert SimScenesDataModule  # the SimScenes check runs at construction, before any rendering


def test_a_cache_of_the_other_box_rule_is_refused_naming_both(tmp_path):
    from helpers import make_dataroot
    from lara.data.nuscenes.cache import CacheMismatch
    from lara.data.nuscenes.datamodule import NuScenesDataModule

    def module(root, **kw):
        return NuScenesDataModule(dataroot=root, batch_size=1, version="v1.0-mini", grid=BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5), **kw)

    data = make_dataroot(tmp_path / "nuscenes")
    cache = tmp_path / "cache"
    module(data, cache_dir=cache, box_raster="centre").prepare_cache(progress=False)
    with pytest.raises(CacheMismatch, match=r"box_raster: cache has 'centre', wanted 'lss'.*data.cache_dir"):
        module(data, cache_dir=cache, box_raster="lss").prepare_data()
    # The default cache folders of the two rules are apart, so switching rule never collides.
    a, b = (module(data, box_raster=r).cache_dir for r in ("lss", "centre"))
    assert a != b and a.name.endswith("-lss")


# ----------------------------------------------------------------------------- encoder and embeddings


def test_b4_has_the_official_batch_norm_and_stochastic_depth():
    cfg = compose(["experiment=paper_setting2_vis0", "data.dataroot=/x", "encoder.pretrained=false"])
    from hydra.utils import instantiate

    enc = instantiate(cfg.encoder)
    bns = [m for m in enc.backbone.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert bns and all(m.eps == 1e-3 and m.momentum == 0.01 for m in bns)
    rates = [b.drop_path.drop_prob for b in enc.backbone.blocks.modules() if hasattr(b, "drop_path") and hasattr(b.drop_path, "drop_prob")]
    assert rates == sorted(rates) and rates[0] < 0.01 and 0.1 < rates[-1] < 0.2  # 0.2 x block index / 32 blocks


def test_pretrained_b4_offline_fails_fast():
    from lara.model.image_encoder import ImageEncoder

    with pytest.raises(RuntimeError, match="encoder.checkpoint="):
        ImageEncoder("efficientnet_b4", pretrained=True, backbone_kwargs={"bn_eps": 1e-3})


def test_learned_query_and_camera_index_start_from_randn_std_1():
    from hydra.utils import instantiate

    torch.manual_seed(0)
    query = instantiate(compose(["query=learned"]).query, grid_shape=(100, 100))
    cam = instantiate(compose(["input_emb=cam_idx"]).input_emb, num_cameras=6000)
    for values in (query.table, cam.values):
        assert abs(float(values.std()) - 1.0) < 0.05


# ----------------------------------------------------------------------------- the pixel a ray goes through


def symmetric_encoder(overrides):
    """An encoder of the config with spatially symmetric weights and its global paths off.

    Every conv averages its window (constant kernel), batch norms are identities, squeeze-excitation
    is removed (before timm's FX extractor traces it into an encoder with `taps`, where its global
    mean would pull every centre towards the image's) and max pools become average pools (a max
    over a constant window sends its gradient to the window's first pixel, not its centre): what is
    left of the receptive field's position is the geometry (padding, strides, the stride-16
    upsampling), which is what the ray pixel must match. Random kernels move the |gradient|
    centroid of a cell by 1-2 px either way (docs/paper_fidelity.md).
    """
    from unittest import mock

    import timm
    from hydra.utils import instantiate
    from timm.models._efficientnet_blocks import SqueezeExcite

    def strip(module):
        for name, child in module.named_children():
            if isinstance(child, SqueezeExcite):
                setattr(module, name, torch.nn.Identity())
            elif isinstance(child, torch.nn.MaxPool2d):
                setattr(module, name, torch.nn.AvgPool2d(child.kernel_size, child.stride, child.padding,
                                                         count_include_pad=False))
            else:
                strip(child)

    create = timm.create_model

    def create_stripped(*args, **kwargs):
        model = create(*args, **kwargs)
        strip(model)
        return model

    with mock.patch.object(timm, "create_model", create_stripped):
        enc = instantiate(compose([*overrides, "encoder.pretrained=false"]).encoder).eval()
    with torch.no_grad():
        for m in enc.modules():
            if isinstance(m, torch.nn.Conv2d):
                m.weight.fill_(1.0 / m.weight[0].numel())
                if m.bias is not None:
                    m.bias.zero_()
            elif isinstance(m, torch.nn.BatchNorm2d):
                m.reset_parameters()
                m.reset_running_stats()
    return enc


def gradient_centroid(enc, hw, cell, scale: int = 0) -> tuple[float, float]:
    """(u, v) centroid of d(sum of output cell `cell` = (row, col)) / d(image), of map `scale` of an unfused encoder."""
    x = torch.ones(1, 3, *hw, requires_grad=True)
    out = enc(x)
    out = out[scale] if isinstance(out, list) else out
    g = torch.autograd.grad(out[0, :, cell[0], cell[1]].sum(), x)[0][0].sum(0).double()  # [H, W]
    assert (g >= 0).all() and g.sum() > 0
    v, u = torch.meshgrid(torch.arange(hw[0]).double(), torch.arange(hw[1]).double(), indexing="ij")
    return float((g * u).sum() / g.sum()), float((g * v).sum() / g.sum())


# (encoder overrides, image size, cells (row, col) per output map): interior cells, whose receptive
# field the image borders cut about symmetrically (a cell next to the border is pulled inwards). The
# paper's 224 x 480, except the TF-padded encoders, whose shifted receptive field the 224 rows cut
# unevenly (v 10.8 there): measured where the border is far.
ENCODERS = {
    "cpu": (["encoder=cpu"], (224, 480), [[(14, 30), (14, 36)]]),
    "efficientnet_b4": (["encoder=efficientnet_b4"], (224, 480), [[(14, 33)]]),
    "tf_efficientnet_b4": (["encoder=tf_efficientnet_b4"], (448, 960), [[(28, 60)]]),
    # the baselines' encoders: Lift-Splat's stride 16 + 32 fused, Simple-BEV's ResNet-101, CVT's two taps
    "lss_efficientnet_b0": (["encoder=lss_efficientnet_b0"], (448, 960), [[(14, 30), (14, 24)]]),
    "simple_bev_resnet101": (["encoder=simple_bev_resnet101"], (448, 800), [[(28, 50)]]),
    "cvt_efficientnet_b4": (["encoder=cvt_efficientnet_b4"], (448, 960), [[(56, 120)], [(14, 30)]]),
}


@pytest.mark.parametrize("name", sorted(ENCODERS))
def test_the_ray_goes_through_the_receptive_field_centre_of_its_cell(name):
    from lara.geometry import feature_pixel_centres

    overrides, hw, cells_per_map = ENCODERS[name]
    enc = symmetric_encoder(overrides)
    for scale, cells in enumerate(cells_per_map):
        stride, offset = enc.strides[scale], enc.pixel_offsets[scale]
        pixels = feature_pixel_centres(-(-hw[0] // stride), -(-hw[1] // stride), stride, offset)  # [h, w, (u, v)]: the rays'
        for cell in cells:
            centroid = gradient_centroid(enc, hw, cell, scale)
            np.testing.assert_allclose(centroid, pixels[cell].tolist(), atol=1.0, err_msg=f"{name} map {scale} cell {cell}")


def test_the_measured_offsets_table_holds_what_each_shipped_encoder_measures():
    # ImageEncoder refuses any other offset for these fused encoders (MEASURED_PIXEL_OFFSETS): the table
    # must hold exactly the value the measurement above checks in each encoder's config file.
    from lara.model.image_encoder import MEASURED_PIXEL_OFFSETS

    measured = {}
    for name, (overrides, _, _) in ENCODERS.items():
        enc = compose(overrides).encoder
        if enc.get("fuse", True):
            measured[(enc.name.split(".")[0], tuple(enc.get("strides", (8, 16))))] = enc.pixel_offset
    assert measured == MEASURED_PIXEL_OFFSETS


def test_the_official_stretched_upsampling_moves_the_centre_off_the_ray():
    enc = symmetric_encoder(["encoder=cpu", "encoder.stride16_resize=stretch"])
    u, v = gradient_centroid(enc, (224, 480), (14, 30))
    assert u - 8 * 30 < -2 and v - 8 * 14 < -2  # measured about -3 px in both axes


def test_stride16_cell_k_lands_on_stride8_cell_2k():
    from lara.model.image_encoder import upsample_stride16

    for size8 in ((7, 15), (8, 16)):
        x16 = torch.zeros(1, 1, 4, 8)
        x16[0, 0, 2, 3] = 1.0
        up = upsample_stride16(x16, size8)
        assert tuple(up.shape[-2:]) == size8
        assert up[0, 0, 4, 6] == 1.0 and up[0, 0, 4, 5] == up[0, 0, 4, 7] == 0.5
    # At the CPU demo's 56 x 120 images (7 x 15 over 4 x 8 cells) it is the official resize, bit for bit.
    x16 = torch.randn(2, 3, 4, 8)
    assert torch.equal(upsample_stride16(x16, (7, 15)), upsample_stride16(x16, (7, 15), "stretch"))


def test_the_stride16_maps_last_row_and_column_are_replicated_as_replicate_padding_would():
    """At 224 x 480 (a 28 x 60 map over 14 x 30 cells) the resize repeats its last row and column: the
    values and the gradient of F.pad(mode="replicate"), in either memory layout."""
    import torch.nn.functional as F

    from lara.model.image_encoder import upsample_stride16

    for layout in (torch.contiguous_format, torch.channels_last):
        x16 = torch.randn(2, 5, 14, 30).contiguous(memory_format=layout).requires_grad_()
        up = upsample_stride16(x16, (28, 60))
        inner = F.interpolate(x16, size=(27, 59), mode="bilinear", align_corners=True)
        expected = F.pad(inner, (0, 1, 0, 1), mode="replicate")
        assert torch.equal(up, expected)
        weights = torch.randn_like(up)
        (grad,) = torch.autograd.grad((up * weights).sum(), x16)
        (expected_grad,) = torch.autograd.grad((expected * weights).sum(), x16)
        torch.testing.assert_close(grad, expected_grad, rtol=1e-5, atol=1e-6)


def test_the_official_codes_later_recipe_is_a_named_choice_over_the_paper_experiment():
    """The paper's AdamW 5e-4 constant, wd 1e-7 stays the default; optim_recipe=official_code gives the code's."""
    paper = compose(["experiment=paper_setting2_vis0", "data.dataroot=/x"])
    assert (paper.optim.lr, paper.optim.weight_decay, paper.scheduler.name) == (5e-4, 1e-7, "constant")
    code = compose(["experiment=paper_setting2_vis0", "optim_recipe=official_code", "data.dataroot=/x"])
    assert (code.optim.lr, code.optim.weight_decay) == (1e-3, 1e-5)
    assert (code.scheduler.name, code.scheduler.step_size_epochs, code.scheduler.gamma) == ("step", 20, 0.1)
    assert set(recipe_differences(code, "paper_setting2_vis0")) == {"optim.lr", "optim.weight_decay", "scheduler.name"}


def test_the_paper_encoder_is_the_tf_port_and_loads_its_timm_weights_offline(tmp_path):
    """experiment=paper_*: timm's port of the TF B4 checkpoint the official code loads, with TF
    "same" padding, read from the file docs/paper_fidelity.md says to save (random weights here)."""
    import timm
    from hydra.utils import instantiate

    cfg = compose(["experiment=paper_setting2_vis0", "data.dataroot=/x"])
    assert (cfg.encoder.name, cfg.encoder.pixel_offset) == ("tf_efficientnet_b4.aa_in1k", 15.0)
    source = timm.create_model("tf_efficientnet_b4.aa_in1k")
    torch.save(source.state_dict(), tmp_path / "tf_efficientnet_b4.pth")
    enc = instantiate(cfg.encoder, checkpoint=str(tmp_path / "tf_efficientnet_b4.pth"))
    assert torch.equal(enc.backbone.conv_stem.weight, source.conv_stem.weight)
    assert type(enc.backbone.conv_stem).__name__ == "Conv2dSame"  # TF "same" padding
    bns = [m for m in enc.backbone.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert all(m.eps == 1e-3 and m.momentum == 0.01 for m in bns)


@pytest.mark.parametrize("devices, accumulate, sync, expected", [
    (4, 1, True, (8, 8)),    # the official code: 4 GPUs x 2 with SyncBatchNorm
    (4, 1, False, (8, 2)),   # DDP without it: each GPU's 2
    (1, 4, True, (8, 2)),    # one device: accumulation reaches 8 for the gradient, batch norm sees 2
    (2, 2, True, (8, 4)),
])
def test_the_samples_batch_norm_normalises_over(devices, accumulate, sync, expected, caplog):
    import logging
    from types import SimpleNamespace

    from lara.training.total_batch import log_total_batch

    trainer = SimpleNamespace(world_size=devices, num_devices=devices, num_nodes=1, accumulate_grad_batches=accumulate)
    log = logging.getLogger("test_bn")
    with caplog.at_level("INFO", logger="test_bn"):
        assert log_total_batch(trainer, 2, sync, log) == expected
    assert f"batch norm normalises over {expected[1]} samples per forward" in caplog.text and "official code: 8" in caplog.text
