"""The baselines at paper scale, built from their experiment configs as training builds them: each
model's trainable parameters against the official model's (docs/baselines.md), and the CPU twins
train end to end on SimScenes."""

import json

import pytest
from hydra import compose as hydra_compose
from hydra import initialize_config_dir

from helpers import CONF, TINY_PRETRAINING, run_cli
from lara.geometry import BevGrid
from lara.training.build import build_model

# Official counts, each from the official repository's model built with random weights (the
# classes copied out of the repository, efficientnet_pytorch 0.7.1, nothing downloaded), less the
# parts the official forward never uses for vehicle segmentation (in parentheses, with their count):
OFFICIAL = {
    # Lift-Splat (src/models.py compile_model, official grid_conf / data_aug_conf, outC 1): 14,291,918
    # with EfficientNet-B0's _conv_head, _bn1 and _fc (1,693,160), which CamEncode never calls
    "lift_splat_setting2_vis0": 12_598_758,
    # CVT (config/model/cvt.yaml + cvt_nuscenes_vehicle.yaml): 1,080,194 with the centre-heatmap channel (65)
    "cvt_setting2_vis40": 1_080_129,
    "cvt_setting1_vis40": 1_160_129,  # the same model on the Setting 1 grid: 50 x 25 learned queries
    # Simple-BEV (nets/segnet.py Segnet(200, 8, 200, latent_dim=128, encoder_type="res101")): 42,048,711
    # with feat_head, instance_offset_head, instance_center_head and 3 loss weights (459,270)
    "simple_bev_setting2_vis0": 41_589_441,
}


def _paper_model(experiment):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", [f"experiment={experiment}", "data.dataroot=/x", "encoder.pretrained=false"])
    return build_model(cfg, num_cameras=6, grid=BevGrid.from_config(cfg.grid), num_outputs=1,
                       image_size=tuple(cfg.data.image_size))


@pytest.mark.parametrize("experiment", sorted(OFFICIAL))
def test_paper_scale_parameters_match_the_official_model(experiment):
    ours = _paper_model(experiment).num_parameters()
    assert abs(ours - OFFICIAL[experiment]) <= 0.01 * OFFICIAL[experiment], (ours, OFFICIAL[experiment])


def test_the_counts_are_exact_but_for_simple_bevs_fusion_norm():
    # Simple-BEV's UpsamplingConcat uses InstanceNorm (no parameters), our ImageEncoder's fusion BatchNorm:
    # 2 x 512 x 2 = 2,048 more; every other count is the official one exactly.
    assert _paper_model("simple_bev_setting2_vis0").num_parameters() - OFFICIAL["simple_bev_setting2_vis0"] == 2048
    assert _paper_model("lift_splat_setting2_vis0").num_parameters() == OFFICIAL["lift_splat_setting2_vis0"]


@pytest.mark.parametrize("model", ["lift_splat", "cvt", "simple_bev"])
def test_the_cpu_twin_trains_end_to_end_from_the_command_line(model, tmp_path):
    """The default recipe's pretrained encoder included (tiny here): CVT's unfused encoder loads the
    backbone of the same fused checkpoint LaRa's default run loads."""
    run = tmp_path / "run"
    run_cli([f"model={model}", "debug=fast_dev_run", f"hydra.run.dir={run}", *TINY_PRETRAINING,
             f"encoder_pretraining.cache_dir={tmp_path / 'encoders'}"], cwd=tmp_path)
    record = json.loads((run / "metrics.json").read_text())
    assert record["status"] == "ok" and record["choices"]["model"] == model
    assert record["config"]["model._target_"].startswith(f"lara.model.{model}.")
    assert record["config"]["encoder_pretraining.task"] == "vehicle_masks"
    assert len(list((tmp_path / "encoders").glob("*.pt"))) == 1


def test_a_cvt_query_grid_that_does_not_divide_the_output_grid_is_refused_naming_the_key(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", ["model=cvt", "model.decoder_blocks=[64,32,16]", *TINY_PRETRAINING,
                                      f"encoder_pretraining.cache_dir={tmp_path}"])
    with pytest.raises(ValueError, match=r"^model.decoder_blocks=\[64, 32, 16\] gives a query grid 2 \*\* 3 times "
                                         r"coarser: bev_downsample=8 does not divide the grid shape 100 x 100"):
        build_model(cfg, num_cameras=6, grid=BevGrid.from_config(cfg.grid), num_outputs=1, image_size=(56, 120))
