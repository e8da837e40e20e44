"""The run record: metrics.json written and read through one dataclass, old files still read."""

import json

import pytest

from lara.atomic import read_json, write_json
from lara.records import (IMPLICIT_VALUES, RESULT_NEUTRAL_KEYS, EvalRecord, RunRecord, config_changes,
                          is_result_neutral, upgraded)

# The keys of metrics.json before the record had a dataclass: every one is still written.
OLD_KEYS = ("status", "error", "overrides", "sweep_name", "choices", "hparams", "config", "best", "final", "test",
            "num_params", "train_samples_per_s", "wall_time_s", "global_step", "epochs", "output_dir", "fit_time_s",
            "checkpoint_best", "checkpoint_last")


def test_record_round_trips_and_keeps_the_old_keys_in_order(tmp_path):
    rec = RunRecord(status="ok", overrides=["seed=1"], hparams={"seed": 1}, best={"val/iou": 0.25, "step": 4})
    rec.write(tmp_path / "metrics.json")
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert tuple(data)[: len(OLD_KEYS)] == OLD_KEYS
    back = RunRecord.read(tmp_path / "metrics.json")
    assert back == rec and back.metric("best.val/iou") == 0.25 and back.seed == 1 and back.finished
    assert back.metric("test.test/iou") is None


def test_an_old_record_is_read_and_unknown_keys_survive(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps({"status": "ok", "overrides": [], "best": {"val/iou": 0.1}, "from_a_later_version": 8}))
    rec = RunRecord.read(path)
    assert rec.config is None and rec.checkpoint_last is None and rec.extra == {"from_a_later_version": 8}
    rec.write(path)
    assert json.loads(path.read_text())["from_a_later_version"] == 8


def test_a_file_that_is_not_a_record_is_named(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("{")
    with pytest.raises(ValueError, match="metrics.json: not valid JSON"):
        RunRecord.read(path)
    assert RunRecord.read_if_any(path) is None
    path.write_text(json.dumps({"status": "ok"}))
    with pytest.raises(ValueError, match="missing 'status' or 'overrides'"):
        RunRecord.read(path)


def test_eval_record_puts_the_metrics_under_the_split(tmp_path):
    rec = EvalRecord(checkpoint="a.ckpt", split="val", values={"val/iou": float("nan")}, drop_cameras=["CAM_BACK"])
    rec.write(tmp_path / "m.json")
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["val"] == {"val/iou": None} and data["drop_cameras"] == ["CAM_BACK"]
    assert EvalRecord.read(tmp_path / "m.json").values == {"val/iou": None}


def test_result_neutral_keys_cover_their_sub_keys_and_never_count_as_changes():
    assert is_result_neutral("logger.mode") and is_result_neutral("hydra.launcher.partition")
    assert not is_result_neutral("latents.N") and not is_result_neutral("loggerx")
    assert "max_minutes" in RESULT_NEUTRAL_KEYS and "existing_run" in RESULT_NEUTRAL_KEYS
    # A record made when a neutral key was still recorded compares equal.
    assert config_changes({"seed": 0, "logger.kind": "csv"}, {"seed": 0}) == []
    assert config_changes({"seed": 0}, {"seed": 1}) == ["seed: 0 -> 1"]
    # an option added since, off (null): a point recorded before it existed is the same config
    assert config_changes({"seed": 0}, {"seed": 0, "latents.logit_scale": None}) == []
    assert config_changes({"seed": 0}, {"seed": 0, "latents.logit_scale": 8.0}) == ["latents.logit_scale: (unset) -> 8.0"]


def test_the_pretrained_encoder_s_cache_path_is_not_part_of_a_result(monkeypatch):
    # A record restored from another machine (another LARA_CACHE) is the same config; the
    # pretraining's own settings are not.
    from helpers import compose
    from lara.records import result_config
    from lara.training.pretrain_encoder import UNKEYED

    assert all(is_result_neutral(f"encoder_pretraining.{key}") for key in UNKEYED)
    configs = []
    for cache in ("/machine/a", "/machine/b"):
        monkeypatch.setenv("LARA_CACHE", cache)
        configs.append(result_config(compose(["trainability=pretrained_residual"])))
    assert config_changes(*configs) == [] and configs[0]["encoder_pretraining.steps"] == 1500
    assert not any(key.startswith("encoder_pretraining.cache_dir") for key in configs[0])
    longer = result_config(compose(["trainability=pretrained_residual", "encoder_pretraining.steps=3000"]))
    assert config_changes(configs[0], longer) == ["encoder_pretraining.steps: 1500 -> 3000"]


def test_a_record_with_a_key_by_its_old_name_reads_as_today():
    old = {"seed": 0, "callbacks.image_every_n_val": 3}
    now = upgraded(old)
    assert now["callbacks.bev_examples.every_n_val"] == 3 and "callbacks.image_every_n_val" not in now
    assert all(now[k] == v for k, v in IMPLICIT_VALUES.items())
    # the logging callbacks are result-neutral; an extra callback is not
    assert config_changes(old, {"seed": 0, "callbacks.bev_examples.every_n_val": 5}) == []
    assert config_changes({"seed": 0}, {"seed": 0, "callbacks.extra.stop._target_": "x.EarlyStop"}) == [
        "callbacks.extra.stop._target_: (unset) -> 'x.EarlyStop'"]


def test_a_composite_embedding_recorded_with_its_parts_as_names_is_the_same_config():
    from helpers import compose
    from lara.records import result_config, upgraded_config

    now = result_config(compose(["input_emb=rays_cam_idx_fourier"]))
    before = {k: v for k, v in now.items() if not k.startswith("input_emb.parts.")}
    before.update({"input_emb.parts": ["rays", "cam_idx", "fourier"],  # as metrics.json held it before
                   "input_emb.options.cam_idx.init_std": now["input_emb.parts.cam_idx.init_std"],
                   "input_emb.options.fourier.num_bands": 25})
    assert config_changes(before, now) == [] and config_changes(now, before) == []
    assert config_changes({**before, "input_emb.options.fourier.num_bands": 10}, now) == [
        "input_emb.parts.fourier.num_bands: 10 -> 25"]
    assert config_changes({**before, "input_emb.parts": ["rays", "cam_idx"]}, now) == [
        "input_emb.parts.fourier._target_: (unset) -> 'lara.embeddings.input.FourierEmbedding'",
        "input_emb.parts.fourier.num_bands: (unset) -> 25"]
    # a checkpoint's nested config
    old = {"seed": 0, "input_emb": {"_target_": "lara.embeddings.input.CompositeEmbedding", "parts": ["rays", "fourier"],
                                    "options": {"fourier": {"num_bands": 4}}}}
    assert upgraded_config(old)["input_emb"] == {"_target_": "lara.embeddings.input.CompositeEmbedding", "parts": {
        "rays": {"_target_": "lara.embeddings.input.RayEmbedding"},
        "fourier": {"_target_": "lara.embeddings.input.FourierEmbedding", "num_bands": 4}}}
    with pytest.raises(ValueError, match=r"input_emb.parts names \['raysx'\], which are not options of conf/input_emb/"):
        upgraded_config({"input_emb": {"parts": ["raysx"]}})


def test_atomic_json_leaves_no_temporary_file(tmp_path):
    write_json(tmp_path / "a.json", {"x": tmp_path})
    assert read_json(tmp_path / "a.json") == {"x": str(tmp_path)}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]
    assert read_json(tmp_path / "missing.json") is None
