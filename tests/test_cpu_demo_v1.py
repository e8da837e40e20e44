"""experiment=cpu_demo_v1: the measured CPU sweeps still resolve to the config they were measured with.

The literal below is the resolved config of the first point of `sweep=input_embeddings_cpu`
(input_emb=rays, seed=0), captured before these sweeps used the bundle, when they pinned
`decoder.residual: true` line by line. The other two sweeps differ from it only in the keys
listed. `max_minutes` (a safety cap, result-neutral) and `data.cache_dir` (needs Hydra's
runtime) are left out. Keys added to the config since are in it with the value that reproduces
the measured behaviour: `model.*` (conf/model/lara.yaml, LaRa's arguments, interpolated from the
measured keys), `logger._target_` (which replaced `logger.kind: wandb`; loggers are
result-neutral), options that are off (latents.init/compete/temperature, encoder_pretraining),
and the conventions the bundle pins to their old values (encoder.pixel_offset, ...). Keys renamed
since, or added with the value they implied before (the Trainer's and the logging callbacks'
targets), are read through lara.records.upgraded, as an old run record is.
"""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from helpers import compose, flatten
from lara.records import upgraded

INPUT_EMBEDDINGS_CPU_FIRST_POINT = {
    'azimuth_bias.fade_steps': 0,
    'azimuth_bias.kappa': 16.0,
    'azimuth_bias.learned': False,
    'callbacks.image_every_n_val': 2,
    'ckpt_path': None,
    'data._target_': 'lara.data.simscenes.SimScenesDataModule',
    'data.batch_size': 4,
    'data.box_raster': 'centre',
    'data.shuffle': 'global_rng',
    'data.total_batch': None,
    'encoder.backbone_kwargs': None,
    'encoder.pixel_offset': 3.5,
    'encoder.stride16_resize': 'stretch',
    'existing_run': 'refuse',
    'learned_embedding_init_std': 0.02,
    'model.latent_competition': False,
    'model.latent_init': 'normal',
    'model.latent_temperature': False,
    'data.cache_dir': None,
    'data.calibration_jitter': True,
    'data.cameras': None,
    'data.grid.resolution': 0.5,
    'data.grid.x_max': 25.0,
    'data.grid.x_min': -25.0,
    'data.grid.y_max': 25.0,
    'data.grid.y_min': -25.0,
    'data.image_size': [56, 120],
    'data.jitter_rotation_deg': 0.5,
    'data.jitter_translation_cm': 2.0,
    'data.min_visibility': 1,
    'data.num_test': 200,
    'data.num_train': 2000,
    'data.num_val': 200,
    'data.num_workers': 0,
    'data.pin_memory': False,
    'data.render_processes': None,
    'data.rig': 'nuscenes',
    'data.scene': None,
    'data.seed': 0,
    'data.tasks': ['vehicle'],
    'data.val_batch_size': None,
    'decoder.bev_cnn_width': 16,
    'decoder.heads': 4,
    'decoder.query_dim': 64,
    'decoder.query_downsample': 2,
    'decoder.residual': True,
    'embed_dim': 128,
    'encoder._target_': 'lara.model.image_encoder.ImageEncoder',
    'encoder.checkpoint': None,
    'encoder.name': 'mobilenetv3_small_100',
    'encoder.out_channels': 128,
    'encoder.pretrained': False,
    'encoder_pretraining': None,
    'fail_for_test': False,
    'grid.resolution': 0.5,
    'grid.x_max': 25.0,
    'grid.x_min': -25.0,
    'grid.y_max': 25.0,
    'grid.y_min': -25.0,
    'input_emb._target_': 'lara.embeddings.input.RayEmbedding',
    'latents.L': 2,
    'latents.M': 128,
    'latents.N': 128,
    'latents.cross_heads': 4,
    'latents.compete': False,
    'latents.init': 'normal',
    'latents.init_std': 1.0,
    'latents.mlp_ratio': 1.0,
    'latents.self_heads': 4,
    'latents.temperature': False,
    'logger.entity': None,
    'logger._target_': 'lightning.pytorch.loggers.WandbLogger',
    'logger.log_model': False,
    'logger.mode': 'offline',
    'logger.project': 'lara-lab',
    'logger.tags': [],
    'matmul_precision': 'high',
    'metrics.distance_bands': [[0, 10], [10, 20], [20, 36]],
    'model._target_': 'lara.model.lara.LaRa',
    'model.azimuth_bias_kappa': 16.0,
    'model.azimuth_bias_learned': False,
    'model.bev_cnn_width': 16,
    'model.cross_heads': 4,
    'model.decoder_heads': 4,
    'model.embed_dim': 128,
    'model.latent_dim': 128,
    'model.latent_init_std': 1.0,
    'model.mlp_ratio': 1.0,
    'model.num_latents': 128,
    'model.num_layers': 2,
    'model.query_dim': 64,
    'model.query_downsample': 2,
    'model.residual_decoder': True,
    'model.self_heads': 4,
    'name': 'lara',
    'optim.lr': 0.002,
    'optim.pos_weight': 2.13,
    'optim.weight_decay': 1e-05,
    'query._target_': 'lara.embeddings.query.CoordsRadialQuery',
    'resume_finished': True,
    'run_test': True,
    'scheduler.gamma': 0.1,
    'scheduler.name': 'cosine',
    'scheduler.step_size_epochs': 20,
    'scheduler.warmup_steps': 100,
    'seed': 0,
    'sweep_name': 'input_embeddings_cpu',
    'trainer.accelerator': 'auto',
    'trainer.check_val_every_n_epoch': 1,
    'trainer.deterministic': False,
    'trainer.devices': 1,
    'trainer.enable_progress_bar': True,
    'trainer.fast_dev_run': False,
    'trainer.gradient_clip_val': 1.0,
    'trainer.limit_test_batches': None,
    'trainer.limit_train_batches': None,
    'trainer.limit_val_batches': None,
    'trainer.log_every_n_steps': 20,
    'trainer.max_epochs': 100,
    'trainer.max_steps': 2500,
    'trainer.num_sanity_val_steps': 0,
    'trainer.precision': None,
    'trainer.strategy': 'auto',
    'trainer.sync_batchnorm': False,
    'trainer.val_check_interval': None,
}

FIRST_POINTS = {
    "input_embeddings_cpu": (["input_emb=rays", "seed=0"], {}),
    "query_embeddings_cpu": (["query=coords_radial", "seed=0"],
                             {"sweep_name": "query_embeddings_cpu", "trainer.max_steps": 3000}),
    "sensitivity_N_cpu": (["latents.N=32", "seed=0"], {"sweep_name": "sensitivity_N_cpu", "latents.N": 32,
                                                        "model.num_latents": 32}),
}


def flat_config(overrides) -> dict:
    cfg = compose(overrides)
    cfg.data.cache_dir = None
    flat = flatten(OmegaConf.to_container(cfg, resolve=True))
    # Limits a run is checked against, where a sweep point may copy its finished run from and how the process
    # allocates memory: not part of what it trains.
    for guard in ("max_minutes", "memory_limit_gib", "reuse_runs_from", "malloc"):
        flat.pop(guard)
    return flat


@pytest.mark.parametrize("sweep", sorted(FIRST_POINTS))
def test_measured_sweep_resolves_as_when_measured(sweep):
    point, differences = FIRST_POINTS[sweep]
    expected = upgraded({**INPUT_EMBEDDINGS_CPU_FIRST_POINT, **differences})  # keys added or renamed since
    got = flat_config([f"sweep={sweep}", *point])
    # An option added since, null (off) now, is the config that was measured (as record.config_changes).
    changed = {k: (expected.get(k, "(unset)"), got.get(k, "(unset)"))
               for k in sorted(set(expected) | set(got)) if expected.get(k, "(unset)") != got.get(k, "(unset)")
               and not (expected.get(k) is None and got.get(k) is None)}
    assert not changed, f"sweep={sweep} no longer resolves as measured (key: (measured, now)): {changed}"


def test_bundle_differs_from_the_azimuth_bias_recipe_by_the_residual_decoder_and_the_v1_conventions():
    # trainability=azimuth_std: the CPU default the bundle was written against (the default is now
    # pretrained_residual, tests/test_geometry_free.py)
    default, bundle = flat_config(["trainability=azimuth_std"]), flat_config(["experiment=cpu_demo_v1"])
    assert {k for k in default if default[k] != bundle[k]} == {
        "decoder.residual", "model.residual_decoder",  # trainability=all
        "encoder.pixel_offset", "encoder.stride16_resize", "learned_embedding_init_std", "data.shuffle",  # conventions=v1
    }
    assert bundle["decoder.residual"] is True and bundle["encoder.pixel_offset"] == 3.5


def test_a_trainability_choice_on_the_command_line_replaces_the_bundle():
    cfg = compose(["sweep=input_embeddings_cpu", "trainability=paper"])
    assert (cfg.decoder.residual, cfg.latents.init_std, cfg.azimuth_bias.kappa) == (False, 0.02, 0.0)
