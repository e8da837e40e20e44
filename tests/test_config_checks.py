"""lara.config_checks: bad sizes are refused before anything is built, and eval keeps to the checkpoint."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from helpers import CONF, REPO, compose
from lara.config_checks import ConfigError, attention_score_gib, config_problems, validate_config
from lara.eval_checks import check_eval_overrides, checkpoint_identity

PYTHON = sys.executable
ENV = {**os.environ, "PYTHONPATH": str(REPO / "src"), "WANDB_MODE": "disabled"}

# (override on top of experiment=tiny, the start of the line that names it). The tiny config has
# latents.M=32, decoder.query_dim=32 and a 20 x 20 grid at 1 m.
REFUSED = [
    ("latents.N=0", "latents.N=0: must be an integer >= 1"),
    ("latents.N=-4", "latents.N=-4: must be an integer >= 1"),
    ("latents.N=2.5", "latents.N=2.5: must be an integer >= 1"),
    ("latents.M=0", "latents.M=0: must be an integer >= 1"),
    ("latents.L=-1", "latents.L=-1: must be an integer >= 0"),
    ("latents.cross_heads=0", "latents.cross_heads=0: must be an integer >= 1"),
    ("latents.self_heads=3", "latents.self_heads=3: must divide latents.M=32"),
    ("latents.cross_heads=5", "latents.cross_heads=5: must divide latents.M=32"),
    ("decoder.heads=3", "decoder.heads=3: must divide decoder.query_dim=32"),
    ("latents.init_std=-1", "latents.init_std=-1: must be a finite number >= 0"),
    ("latents.mlp_ratio=0", "latents.mlp_ratio=0: must be a finite number > 0"),
    ("embed_dim=0", "embed_dim=0: must be an integer >= 1"),
    ("decoder.query_dim=0", "decoder.query_dim=0: must be an integer >= 1"),
    ("decoder.bev_cnn_width=0", "decoder.bev_cnn_width=0: must be an integer >= 1"),
    ("decoder.query_downsample=3", "decoder.query_downsample=3: must divide the grid's 20 x 20 cells"),
    ("decoder.query_downsample=0", "decoder.query_downsample=0: must be an integer >= 1"),
    ("azimuth_bias.fade_steps=-5", "azimuth_bias.fade_steps=-5: must be an integer >= 0"),
    ("encoder.out_channels=0", "encoder.out_channels=0: must be an integer >= 1"),
    ("input_emb=fourier input_emb.num_bands=-1", "input_emb.num_bands=-1: must be an integer >= 0"),
    ("input_emb=petr input_emb.num_depths=0", "input_emb.num_depths=0: must be an integer >= 1"),
    ("input_emb=petr input_emb.depth_max=0.5", "input_emb.depth_max=0.5: must be > input_emb.depth_min=1.0"),
    ("input_emb=cam_idx_fourier +input_emb.options.fourier.num_bands=4",
     "input_emb.options={'fourier': {'num_bands': 4}}: a part's options are its own keys now: set input_emb.parts.<name>"),
    ("input_emb=cam_idx_fourier input_emb.parts.fourier.num_bands=-2",
     "input_emb.parts.fourier.num_bands=-2: must be an integer >= 0"),
    ("query=learned query.dim=0", "query.dim=0: must be an integer >= 1"),
    ("data.image_size=[30,64]", "data.image_size=[30, 64]: must be multiples of the encoder stride 8"),
    ("data.image_size=[64,64]", "data.image_size=[64, 64]: H must be <= 36 for W=64"),
    ("data.image_size=[32]", "data.image_size=[32]: must be [H, W]"),
    ("grid.resolution=0", "grid.resolution=0: must be a finite number > 0"),
    ("grid.resolution=0.3", "grid.resolution=0.3: must divide the grid's extents into whole cells (x: 20.0 m"),
    ("grid.x_max=-20", "grid.x_max=-20.0: must be > grid.x_min=-10.0"),
    ("data.batch_size=0", "data.batch_size=0: must be an integer >= 1"),
    ("data.val_batch_size=-1", "data.val_batch_size=-1: must be an integer >= 1"),
    ("data.num_workers=-1", "data.num_workers=-1: must be an integer >= 0"),
    ("data.num_train=0", "data.num_train=0: must be an integer >= 1"),
    ("data.num_train=1", "data.num_train=1: must be >= data.batch_size=2"),
    ("data.num_val=0", "data.num_val=0: must be an integer >= 1 (without validation no best checkpoint"),
    ("data.num_test=0", "data.num_test=0: must be >= 1 when run_test=true"),
    ("data.min_visibility=5", "data.min_visibility=5: must be an integer in [1, 4]"),
    ("data.tasks=[cars]", "data.tasks=['cars']: must be a non-empty list of distinct tasks"),
    ("optim.lr=-1", "optim.lr=-1: must be a finite number > 0"),
    ("optim.lr=0", "optim.lr=0: must be a finite number > 0"),
    ("optim.lr=nan", "optim.lr=nan: must be a finite number > 0"),
    ("compile=fast", "compile='fast': must be true or false"),
    ("malloc=jemalloc", "malloc='jemalloc': must be one of auto, keep, system"),
    ("optim.weight_decay=-0.1", "optim.weight_decay=-0.1: must be a finite number >= 0"),
    ("optim.pos_weight=0", "optim.pos_weight=0: must be a finite number > 0"),
    ("scheduler.name=linear", "scheduler.name='linear': must be one of constant, step, cosine"),
    ("scheduler.warmup_steps=-1", "scheduler.warmup_steps=-1: must be an integer >= 0"),
    ("scheduler.warmup_steps=5", "scheduler.warmup_steps=5: must be <= trainer.max_steps=4"),
    ("scheduler.gamma=0", "scheduler.gamma=0: must be a finite number > 0 and <= 1.0"),
    ("trainer.max_steps=0", "trainer.max_steps=0: must be an integer >= 1, or -1 (-1: bounded by max_epochs)"),
    ("trainer.max_epochs=0", "trainer.max_epochs=0: must be an integer >= 1, or -1 or null"),
    ("trainer.max_steps=-1 trainer.max_epochs=-1 max_minutes=null", "trainer.max_epochs=-1: with trainer.max_steps=-1"),
    ("trainer.limit_val_batches=0", "trainer.limit_val_batches=0: must be an integer >= 1 (batches)"),
    ("trainer.limit_train_batches=1.5", "trainer.limit_train_batches=1.5: must be an integer >= 1"),
    ("trainer.devices=0", "trainer.devices=0: must be an integer >= 1"),
    ("seed=abc", "seed='abc': must be an integer in [0, 4294967295]"),
    ("seed=-1", "seed=-1: must be an integer in [0, 4294967295]"),
    ("data.seed=1.5", "data.seed=1.5: must be an integer in [0, 4294967295]"),
    ("max_minutes=-3", "max_minutes=-3: must be a finite number > 0, or null (null: no time limit)"),
    ("callbacks.bev_examples.every_n_val=0", "callbacks.bev_examples.every_n_val=0: must be an integer >= 1"),
    ("+callbacks.image_every_n_val=3", "callbacks.image_every_n_val=3: renamed: set callbacks.bev_examples.every_n_val"),
    ("metrics.distance_bands=[[5,0]]", "metrics.distance_bands[0]=[5, 0]: must be a list of [lo, hi] pairs"),
    ("metrics.distance_bands=[[-1,5]]", "metrics.distance_bands[0]=[-1, 5]: must be a list of [lo, hi] pairs"),
    ("metrics.distance_bands=[[0,10,20]]", "metrics.distance_bands[0]=[0, 10, 20]: must be a list of [lo, hi]"),
    ("metrics.distance_bands=[[0,10],[5,15]]", "metrics.distance_bands[1]=[5, 15]: must be a list of [lo, hi] pairs"),
    ("metrics.distance_bands=5", "metrics.distance_bands=5: must be a list of [lo, hi] pairs"),
]


@pytest.mark.parametrize("overrides,line", REFUSED, ids=[o for o, _ in REFUSED])
def test_each_refused_value_is_named_with_what_is_allowed(overrides, line):
    problems = config_problems(compose(["experiment=tiny", *overrides.split()]))
    assert any(p.startswith(line) for p in problems), problems
    assert len(problems) == 1, problems  # one bad value, one line: no knock-on complaints


def test_every_problem_is_listed_at_once():
    cfg = compose(["experiment=tiny", "latents.N=0", "seed=abc", "optim.lr=-1", "data.num_val=0"])
    with pytest.raises(ConfigError) as err:
        validate_config(cfg)
    lines = str(err.value).splitlines()
    assert lines[0].startswith("4 config values cannot make a run")
    assert [line.split("=")[0].strip() for line in lines[1:]] == ["seed", "latents.N", "data.num_val", "optim.lr"]


def sweep_points(path: Path) -> list[list[str]]:
    """Every value of every swept key once: the first point, then one point per other value."""
    params = OmegaConf.load(path).hydra.sweeper.params
    grid = {k: [v.strip() for v in str(values).split(",")] for k, values in params.items()}
    first = {k: values[0] for k, values in grid.items()}
    points = [first] + [{**first, k: v} for k, values in grid.items() for v in values[1:]]
    return [[f"sweep={path.stem}", *(f"{k}={v}" for k, v in point.items())] for point in points]


SHIPPED = (
    [[]]
    + [[f"experiment={p.stem}"] for p in sorted((CONF / "experiment").glob("*.yaml"))]
    + [[f"trainability={p.stem}"] for p in sorted((CONF / "trainability").glob("*.yaml"))]
    + [[f"input_emb={p.stem}"] for p in sorted((CONF / "input_emb").glob("*.yaml"))]
    + [[f"query={p.stem}"] for p in sorted((CONF / "query").glob("*.yaml"))]
    + [[f"grid={p.stem}"] for p in sorted((CONF / "grid").glob("*.yaml"))]
    + [["data=nuscenes", f"trainer={p.stem}"] for p in sorted((CONF / "trainer").glob("*.yaml"))]
    + [point for p in sorted((CONF / "sweep").glob("*.yaml")) for point in sweep_points(p)]
)


@pytest.mark.parametrize("overrides", SHIPPED, ids=lambda o: " ".join(o) or "default")
def test_every_shipped_config_and_sweep_point_passes(overrides):
    cfg = compose(overrides)
    if OmegaConf.is_missing(cfg.data, "dataroot"):  # nuScenes: the user's folder
        cfg = compose([*overrides, "data.dataroot=/path/to/nuscenes"])
    assert config_problems(cfg) == []


def test_a_value_the_user_must_give_is_named_alone():
    assert config_problems(compose(["data=nuscenes"])) == [
        "data.dataroot=???: must be set on the command line (data.dataroot=<value>)"]


def test_a_run_without_an_end_is_refused_and_one_with_a_time_limit_is_not():
    unbounded = ["experiment=tiny", "trainer.max_steps=-1"]
    for epochs in ("null", "-1"):
        problems = config_problems(compose([*unbounded, f"trainer.max_epochs={epochs}"]))
        assert len(problems) == 1 and problems[0].startswith(f"trainer.max_epochs={epochs}: ") and "no end" in problems[0]
    assert config_problems(compose([*unbounded, "trainer.max_epochs=null", "max_minutes=5"])) == []
    assert config_problems(compose([*unbounded, "trainer.max_epochs=3"])) == []


def test_sizes_whose_attention_cannot_fit_in_memory_are_refused_unless_the_user_overrides():
    # experiment=tiny: 6 cameras x 4 x 8 tokens, a 10 x 10 query grid, batch 2, 1 self-attention layer
    # with 2 heads: N = 100,000 latents need 2 x 100,000^2 self-attention scores a sample, kept twice
    # in fp32: 2 x 2e10 x 8 B = 298 GiB, with the cross-attention and decoder terms.
    expected = attention_score_gib(batch=2, cameras=6, image_hw=(32, 64), num_latents=100_000, layers=1,
                                   cross_heads=1, self_heads=2, decoder_heads=2, queries=100)
    assert 2 * 2 * 100_000**2 * 8 / 1024**3 < expected < 2 * (2 * 100_000**2 + 200 * 100_000 + 192 * 100_000) * 8 / 1024**3 + 1
    problems = config_problems(compose(["experiment=tiny", "latents.N=100000", "memory_limit_gib=64"]))
    assert len(problems) == 1 and problems[0].startswith("latents.N=100000: ")
    assert f"{expected:,.1f} GiB" in problems[0] and "memory_limit_gib (64.0 GiB)" in problems[0]
    assert config_problems(compose(["experiment=tiny", "latents.N=100000", "memory_limit_gib=null"])) == []
    assert config_problems(compose(["experiment=tiny", "latents.N=1000", "memory_limit_gib=64"])) == []
    assert config_problems(compose(["experiment=tiny", "memory_limit_gib=big"]))[0].startswith("memory_limit_gib='big'")


def test_a_cache_dir_that_is_a_file_is_named(tmp_path):
    (tmp_path / "afile").write_text("")
    problems = config_problems(compose(["experiment=tiny", f"data.cache_dir={tmp_path / 'afile' / 'sub'}"]))
    assert problems == [f"data.cache_dir='{tmp_path / 'afile' / 'sub'}': must be a folder, and {tmp_path / 'afile'} is a file"]


def test_the_checks_import_no_torch():
    code = "import sys, lara.config_checks; print(sorted(m for m in ('torch', 'lightning') if m in sys.modules))"
    out = subprocess.run([PYTHON, "-c", code], env=ENV, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_train_cli_refuses_a_bad_size_in_seconds(tmp_path):
    start = time.time()
    p = subprocess.run([PYTHON, str(REPO / "src" / "train.py"), "latents.N=0", f"hydra.run.dir={tmp_path / 'run'}"],
                       cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    elapsed = time.time() - start
    assert p.returncode != 0
    assert "latents.N=0: must be an integer >= 1 (number of latents)" in p.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()
    assert not (tmp_path / ".cache").exists()  # no SimScenes split was rendered
    assert elapsed < 30, f"took {elapsed:.1f} s"  # measured 1.6 s; the limit allows for a busy machine


# ----------------------------------------------------------------------------- eval


def tiny_checkpoint_config() -> dict:
    cfg = compose(["experiment=tiny", "input_emb=fourier"])
    cfg.data.cache_dir = None  # resolving the default needs Hydra's runtime
    return OmegaConf.to_container(cfg, resolve=True)


def eval_config(*overrides):
    return compose(["ckpt_path=x.ckpt", *overrides], config_name="eval")


def test_eval_accepts_its_own_keys_and_values_equal_to_the_checkpoints():
    check_eval_overrides(eval_config("split=val", "eval.extrinsic_noise_deg=1.0", "grid=cpu"), tiny_checkpoint_config())
    check_eval_overrides(eval_config("+input_emb=fourier", "+latents.N=8"), tiny_checkpoint_config())


def test_eval_refuses_model_choices_that_differ_from_the_checkpoints():
    with pytest.raises(ConfigError) as err:
        check_eval_overrides(eval_config("+input_emb=rays", "+latents.N=64", "+latents.typo=1"),
                             tiny_checkpoint_config())
    message = str(err.value)
    assert ("input_emb._target_='lara.embeddings.input.RayEmbedding': the checkpoint was trained with "
            "input_emb._target_='lara.embeddings.input.FourierEmbedding'") in message
    assert "latents.N=64: the checkpoint was trained with latents.N=8" in message
    assert "latents.typo=1: the checkpoint's config has no such key" in message
    assert len(message.splitlines()) == 4  # the header and one line per override


def test_eval_names_only_the_class_of_another_embedding_not_its_options():
    with pytest.raises(ConfigError) as err:
        check_eval_overrides(eval_config("+input_emb=petr"), tiny_checkpoint_config())
    assert [line.strip() for line in str(err.value).splitlines()[1:]] == [
        "input_emb._target_='lara.embeddings.input.PetrEmbedding': the checkpoint was trained with "
        "input_emb._target_='lara.embeddings.input.FourierEmbedding'"]


def test_checkpoint_identity_is_the_files_hash_and_model_config(tmp_path):
    path = tmp_path / "x.ckpt"
    path.write_bytes(b"not really a checkpoint, but hashed all the same" * 50_000)  # > one 1 MiB read block
    config = tiny_checkpoint_config()
    ident = checkpoint_identity(path, {"lara_config": config, "lara_choices": {"input_emb": "fourier"}})
    assert ident["checkpoint_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert ident["checkpoint_model"]["latents"]["N"] == 8
    assert ident["checkpoint_model"]["input_emb"]["_target_"].endswith("FourierEmbedding")
    assert "optim" not in ident["checkpoint_model"] and "data" not in ident["checkpoint_model"]
    assert ident["checkpoint_choices"] == {"input_emb": "fourier"}
    json.dumps(ident)  # it goes into metrics.json


def cli(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, str(REPO / "src" / script), *args], cwd=cwd, env=ENV, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A finished tiny training run (fourier input embedding): its dir."""
    root = tmp_path_factory.mktemp("tiny_run")
    p = cli("train.py", "experiment=tiny", "input_emb=fourier", "run_test=false", "hydra.run.dir=run", cwd=root)
    assert p.returncode == 0, p.stderr[-3000:]
    return root / "run"


def test_eval_cli_refuses_another_input_embedding_than_the_checkpoints(tiny_run, tmp_path):
    ckpt = tiny_run / "checkpoints" / "last.ckpt"
    p = cli("eval.py", f"ckpt_path={ckpt}", "+input_emb=rays", "hydra.run.dir=ev", cwd=tmp_path)
    assert p.returncode != 0
    assert ("input_emb._target_='lara.embeddings.input.RayEmbedding': the checkpoint was trained with "
            "input_emb._target_='lara.embeddings.input.FourierEmbedding'") in p.stderr
    assert not (tmp_path / "ev" / "metrics.json").exists()


def test_eval_metrics_record_the_checkpoints_hash_and_model(tiny_run, tmp_path):
    ckpt = tiny_run / "checkpoints" / "last.ckpt"
    p = cli("eval.py", f"ckpt_path={ckpt}", "split=val", "+input_emb=fourier", "hydra.run.dir=ev", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    record = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert record["checkpoint_sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert record["checkpoint_model"]["input_emb"]["_target_"] == "lara.embeddings.input.FourierEmbedding"
    assert record["checkpoint_model"]["latents"]["N"] == 8
    assert record["checkpoint_choices"]["input_emb"] == "fourier"
    assert record["malloc"] == ("keep" if sys.platform.startswith("linux") else "system")  # eval's malloc: auto
    # the summary table shows the evaluated split's IoU, and no training rows it has no value for
    assert re.search(r"val val/iou\s", p.stdout), p.stdout
    assert "num_samples" in p.stdout and "num_params" not in p.stdout


def test_eval_takes_its_own_malloc_and_refuses_an_unknown_one(tiny_run, tmp_path):
    ckpt = tiny_run / "checkpoints" / "last.ckpt"  # trained with malloc=auto: eval's choice is its own
    p = cli("eval.py", f"ckpt_path={ckpt}", "split=val", "malloc=system", "hydra.run.dir=ev", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads((tmp_path / "ev" / "metrics.json").read_text())["malloc"] == "system"
    p = cli("eval.py", f"ckpt_path={ckpt}", "split=val", "malloc=jemalloc", "hydra.run.dir=ev2", cwd=tmp_path)
    assert p.returncode != 0 and "malloc='jemalloc': must be one of auto, keep, system" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "ev2" / "metrics.json").exists()


def test_eval_num_samples_evaluates_that_many_samples_of_the_split(tiny_run, tmp_path, monkeypatch):
    """The final weights on a larger held-out set: eval.num_samples replaces the checkpoint's
    data.num_test for the evaluation only, and metrics.json says how many samples it scored."""
    from lara.evaluation import evaluate_checkpoint as eval_checkpoint

    built = []
    real = eval_checkpoint.build_datamodule
    monkeypatch.setattr(eval_checkpoint, "build_datamodule", lambda cfg: built.append(real(cfg)) or built[-1])
    monkeypatch.chdir(tmp_path)  # outside Hydra, evaluate() writes metrics.json in the cwd
    ckpt = tiny_run / "checkpoints" / "last.ckpt"
    for n, expected in ((None, 4), (6, 6)):  # tiny's data.num_test is 4
        given = [] if n is None else [f"eval.num_samples={n}"]
        record = eval_checkpoint.evaluate(compose([f"ckpt_path={ckpt}", *given], config_name="eval"))
        assert len(built[-1].dataset("test")) == expected
        assert record.num_samples == expected
        assert json.loads((tmp_path / "metrics.json").read_text())["num_samples"] == expected
        assert 0.0 <= record.values["test/iou"] <= 1.0


@pytest.mark.parametrize("value, message", [
    (0, "eval.num_samples=0: a positive whole number of samples, or null"),
    (2.5, "eval.num_samples=2.5: a positive whole number of samples, or null"),
    (True, "eval.num_samples=True: a positive whole number of samples, or null"),
])
def test_eval_num_samples_refuses_what_is_not_a_count(value, message):
    from lara.evaluation.evaluate_checkpoint import split_size

    with pytest.raises(ConfigError) as e:
        split_size(value, "test", {"_target_": "lara.data.simscenes.SimScenesDataModule", "num_test": 200})
    assert str(e.value) == message


def test_eval_num_samples_is_refused_for_a_dataset_with_fixed_splits():
    from lara.evaluation.evaluate_checkpoint import split_size

    nuscenes = compose(["data=nuscenes"]).data
    assert split_size(None, "val", nuscenes) == ({}, None)  # nothing asked, nothing refused
    with pytest.raises(ConfigError, match=r"eval.num_samples=1000: the data config \(lara.data.nuscenes.* has no "
                                          r"num_val key: its val split has a fixed size"):
        split_size(1000, "val", nuscenes)
    assert split_size(1000, "val", {"num_val": 200}) == ({"num_val": 1000}, 1000)


@pytest.mark.parametrize("script", ["train.py", "eval.py"])
def test_an_output_dir_that_cannot_be_created_is_named_in_one_line(script, tmp_path):
    (tmp_path / "a_file").write_text("")
    run_dir = tmp_path / "a_file" / "run"
    p = cli(script, "experiment=tiny" if script == "train.py" else "ckpt_path=x.ckpt", f"hydra.run.dir={run_dir}",
            cwd=tmp_path)
    assert p.returncode == 1
    assert p.stderr.strip() == f"error: hydra.run.dir={run_dir}: cannot create it, {tmp_path / 'a_file'} is a file"


def test_the_write_check_leaves_nothing_behind(tmp_path):
    from lara.config_checks import check_writable_dir

    check_writable_dir("hydra.run.dir", tmp_path / "new" / "run")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ConfigError, match=r"hydra.sweep.dir=/proc/lara/x: cannot write in /proc"):
        check_writable_dir("hydra.sweep.dir", "/proc/lara/x")


def test_a_derived_model_key_is_refused_naming_the_key_to_set():
    problems = config_problems(compose(["experiment=tiny", "model.num_latents=64", "model.decoder_heads=4"]))
    assert problems == [
        "model.num_latents=64: is derived from latents.N: set latents.N=64 instead (the run's name, tags and "
        "metrics.json read that key)",
        "model.decoder_heads=4: is derived from decoder.heads: set decoder.heads=4 instead (the run's name, tags and "
        "metrics.json read that key)"]
    assert config_problems(compose(["experiment=tiny", "latents.N=64"])) == []
    assert config_problems(compose(["experiment=tiny", "model.num_latents=${latents.N}"])) == []  # still derived
