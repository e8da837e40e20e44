"""Sweep files, launchers and fault-tolerant sweeps, end to end on tiny CPU runs."""

import json
import subprocess
from pathlib import Path

import nbformat
import pytest
import yaml
from hydra.utils import instantiate
from nbclient import NotebookClient
from omegaconf import OmegaConf

from helpers import CONF, REPO, compose_train, run_cli
from lara.analysis.report import load_runs, summarise, swept_keys, write_report
from lara.group_choices import dropped_choices

SWEEPS = sorted((REPO / "sweeps").glob("*.yaml"))
CPU_SWEEPS = [p for p in SWEEPS if p.stem.endswith("_cpu")]
PAPER_SWEEPS = [p for p in SWEEPS if not p.stem.endswith("_cpu")]


def grid_of(path: Path) -> dict[str, list[str]]:
    params = OmegaConf.load(path).hydra.sweeper.params
    return {k: [v.strip() for v in str(vals).split(",")] for k, vals in params.items()}


# ---- the sweep files -------------------------------------------------------------------------

@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_sweep_file_is_a_seeded_grid_in_a_stable_dir(path):
    cfg = OmegaConf.load(path)
    assert cfg.sweep_name == path.stem
    # A stable dir (no timestamp): re-running the same sweep finds and skips its finished points.
    assert cfg.hydra.sweep.dir == f"multirun/{path.stem}"
    grid = grid_of(path)
    assert len(grid["seed"]) >= 2, "seeds are a swept key"
    factors = 2 if path.stem in SCREENING_SWEEPS else 1
    assert sum(len(v) > 1 for k, v in grid.items() if k != "seed") == factors, f"{factors} ablation factor(s) per sweep"


@pytest.mark.parametrize("path", PAPER_SWEEPS, ids=lambda p: p.stem)
def test_paper_sweeps_use_the_paper_experiments(path):
    """One experiment: the sweep file's `override /experiment:`; several: an ablation factor of the grid."""
    grid = grid_of(path)
    defaults = OmegaConf.load(path).get("defaults", [])
    chosen = [d["override /experiment"] for d in defaults if "override /experiment" in d]
    assert bool(chosen) != ("experiment" in grid), f"{path.name}: the experiment is chosen one way"
    experiments = chosen or grid["experiment"]
    assert len(experiments) > 1 or "experiment" not in grid
    # LaRa's paper recipes, or (sweep=table1) a baseline's own: each a nuScenes bundle
    assert all((CONF / "experiment" / f"{e}.yaml").exists() and (e.startswith("paper_setting") or any(
        e.startswith(f"{m}_setting") for m in ("lift_splat", "cvt", "simple_bev"))) for e in experiments)
    assert len(grid["seed"]) >= 3


# Studies of the CPU recipe itself, with no paper-scale counterpart.
CPU_ONLY_SWEEPS = {
    "trainability_cpu", "azimuth_fade_cpu", "geometry_free_search_cpu",
    "input_embeddings_fourier_query_geometry_free_cpu",
}
# Screenings of recipes x input embeddings: two factors.
SCREENING_SWEEPS = {"geometry_free_search_cpu"}


@pytest.mark.parametrize("path", CPU_SWEEPS, ids=lambda p: p.stem)
def test_cpu_sweeps_are_cpu_twins_without_a_clock(path):
    cfg = OmegaConf.load(path)
    assert "experiment" not in grid_of(path), "CPU twins run the SimScenes default, not a nuScenes bundle"
    # No wall-clock cap decides a result: every point trains its full schedule, and the header
    # says how many points there are.
    assert cfg.get("max_minutes") is None, f"{path.name} sets max_minutes"
    points = 1
    for values in grid_of(path).values():
        points *= len(values)
    assert f"{points} points" in path.read_text(), f"{path.name}: header must state its {points} points"
    if path.stem not in CPU_ONLY_SWEEPS:
        # input_embeddings_cpu, _geometry_free_cpu and _pretrained_residual_cpu are all twins of input_embeddings
        paper_twin = path.with_name(path.stem.removesuffix("_cpu").removesuffix("_geometry_free")
                                    .removesuffix("_pretrained_residual") + ".yaml")
        assert paper_twin.exists()


def test_the_wandb_sweep_files_are_generated_from_the_hydra_sweeps():
    from lara.wandb_sweeps import stale_files

    assert stale_files() == [], "sweeps/wandb/ is out of date: run python src/wandb_sweeps.py"
    check = run_cli(["--check"], REPO, script="wandb_sweeps.py", check=False)
    assert check.returncode == 0, check.stderr


def test_a_hand_edited_or_orphaned_wandb_sweep_file_is_named(tmp_path, monkeypatch):
    import lara.wandb_sweeps as ws

    monkeypatch.setattr(ws, "WANDB_DIR", tmp_path)
    assert len(ws.write_all()) == len(SWEEPS) and ws.stale_files() == []
    edited = tmp_path / SWEEPS[0].name
    edited.write_text(edited.read_text().replace("seed:", "seeds:"))
    (tmp_path / "gone.yaml").write_text("program: src/train.py\n")
    assert ws.stale_files() == [edited, tmp_path / "gone.yaml"]
    ws.write_all()
    assert ws.stale_files() == [] and not (tmp_path / "gone.yaml").exists()


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_wandb_sweep_matches_the_hydra_grid(path):
    spec = yaml.safe_load((path.parent / "wandb" / path.name).read_text())
    assert spec["method"] == "grid" and spec["metric"] == {"name": "best/val/iou", "goal": "maximize"}
    assert {k: [str(v) for v in p["values"]] for k, p in spec["parameters"].items()} == grid_of(path)
    assert f"sweep={path.stem}" in spec["command"] and "${args_no_hyphens}" in spec["command"]


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_every_sweep_point_composes(path):
    grid = grid_of(path)
    first = [f"{k}={v[0]}" for k, v in grid.items()]
    last = [f"{k}={v[-1]}" for k, v in grid.items()]
    for point in (first, last):
        cfg = compose_train([f"sweep={path.stem}", *point])
        assert cfg.sweep_name == path.stem
        # every swept group choice keeps its values under the sweep file (lara.group_choices)
        assert dropped_choices(cfg, list(cfg.hydra.overrides.task), dict(cfg.hydra.runtime.choices)) == []
        assert str(cfg.hydra.sweep.dir) == f"multirun/{path.stem}"


def test_a_swept_key_on_the_command_line_replaces_the_sweep_files_values():
    """docs/sweeps.md splits a named sweep over processes (`seed=2 latents.L=4`): Hydra's basic
    sweeper reads the sweep file's params, then the command line, and the later value of a key wins."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    path = REPO / "sweeps" / "sensitivity_L_pretrained_residual_cpu.yaml"
    grid = grid_of(path)
    assert grid == {"seed": ["0", "1", "2"], "latents.L": ["1", "2", "3", "4"]}
    file_params = [f"{k}={','.join(v)}" for k, v in grid.items()]  # as BasicSweeper._parse_config gives them

    def points(*command_line):
        overrides = OverridesParser.create().parse_overrides([*file_params, *command_line])
        (batch,) = BasicSweeper.split_arguments(overrides, max_batch_size=None)
        return sorted(tuple(point) for point in batch)

    assert len(points()) == 12
    assert points("seed=2", "latents.L=4") == [("seed=2", "latents.L=4")]
    assert points("seed=1") == [("seed=1", f"latents.L={v}") for v in "1234"]
    assert points("latents.L=1,4", "seed=0") == [("seed=0", "latents.L=1"), ("seed=0", "latents.L=4")]


# ---- launchers -------------------------------------------------------------------------------

def test_slurm_launcher_writes_one_ddp_job_per_point(tmp_path, monkeypatch):
    """Dry run: the real hydra-submitit launcher and submitit's sbatch text, without sbatch."""
    import submitit
    from submitit.slurm.slurm import SlurmExecutor

    scripts, requeues = [], []

    class DryRunExecutor(submitit.AutoExecutor):
        def map_array(self, fn, *iterables):
            n = len(iterables[0])
            requeues.append(self._executor.max_num_timeout)
            scripts.append((n, self._executor._make_submission_file_text(self._executor._submitit_command_str, "0")))

            class Done:
                def results(self):
                    return ["not run"]

            return [Done() for _ in range(n)]

    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 1))  # no srun on this machine
    monkeypatch.setattr(submitit, "AutoExecutor", DryRunExecutor)
    cfg = compose_train(["launcher=slurm", "trainer.devices=4", "hydra.launcher.nodes=2",
                         "hydra.launcher.partition=gpu", "hydra.launcher.timeout_min=600",
                         f"hydra.sweep.dir={tmp_path}"])
    # Lightning's side of the job: DDP over devices x nodes.
    assert cfg.trainer.strategy == "ddp" and cfg.trainer.devices == 4 and cfg.trainer.num_nodes == 2
    launcher = instantiate(cfg.hydra.launcher)
    launcher.setup(hydra_context=None, task_function=None, config=cfg)
    results = launcher.launch([["latents.N=64"], ["latents.N=128"]], initial_job_idx=0)
    assert results == ["not run", "not run"]
    (n, script), = scripts
    assert n == 2  # one array task per sweep point
    for line in ("#SBATCH --ntasks-per-node=4", "#SBATCH --gpus-per-node=4", "#SBATCH --nodes=2",
                 "#SBATCH --partition=gpu", "#SBATCH --time=600", f"#SBATCH --output={tmp_path}/.submitit/"):
        assert line in script, f"{line!r} not in the sbatch script:\n{script}"
    assert "srun" in script and "submitit.core._submit" in script
    # requeue: USR2 signal_delay_s before the limit (the run checkpoints on it), time-outs requeued
    # up to max_num_timeout times, a job SLURM may requeue
    assert cfg.hydra.launcher.max_num_timeout > 0 and requeues == [cfg.hydra.launcher.max_num_timeout]
    for line in (f"#SBATCH --signal=USR2@{cfg.hydra.launcher.signal_delay_s}", "#SBATCH --requeue",
                 "#SBATCH --open-mode=append"):
        assert line in script, f"{line!r} not in the sbatch script:\n{script}"


def test_joblib_launcher_config():
    cfg = compose_train(["launcher=joblib"])
    assert cfg.hydra.launcher._target_.endswith("JoblibLauncher") and cfg.hydra.launcher.n_jobs == 2


# ---- end to end on tiny runs -----------------------------------------------------------------

def train(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """A tiny multirun sweep: `train.py -m experiment=tiny *args`."""
    return run_cli(["-m", "experiment=tiny", *args], cwd, check=False)


def metrics_of(sweep_dir: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sweep_dir.glob("*/metrics.json")}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """A 2-point sweep whose second point fails on purpose (fail_for_test=true)."""
    sweep_dir = tmp_path_factory.mktemp("multirun") / "tiny"
    # logger and progress-bar overrides stay out of the dir names (checked below).
    result = train("fail_for_test=false,true", "logger=none", "trainer.enable_progress_bar=false",
                   f"hydra.sweep.dir={sweep_dir}", cwd=sweep_dir.parent)
    assert result.returncode == 0, result.stderr[-3000:]
    return sweep_dir


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_failing_point_is_recorded_and_the_sweep_goes_on(tiny_sweep):
    metrics = metrics_of(tiny_sweep)
    # Output dirs are the points' overrides: distinct per point, stable across re-runs.
    assert set(metrics) == {"experiment=tiny,fail_for_test=False", "experiment=tiny,fail_for_test=True"}
    assert metrics["experiment=tiny,fail_for_test=False"]["status"] == "ok"
    failed = metrics["experiment=tiny,fail_for_test=True"]
    assert failed["status"] == "failed" and failed["error"].startswith("RuntimeError: fail_for_test")


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_report_of_the_tiny_sweep(tiny_sweep, tmp_path):
    out = write_report(tiny_sweep, tmp_path)
    rows = {r.label: r for r in out["summary"].rows}
    assert rows["False"].n_ok == 1 and rows["True"].n_failed == 1 and rows["True"].n_ok == 0
    text = out["markdown"].read_text()
    assert "### Failed runs" in text and "RuntimeError: fail_for_test" in text
    assert out["plot"].read_bytes()[:4] == b"\x89PNG"
    assert out["csv"].read_text().splitlines()[0].startswith("fail_for_test,iou_mean")


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_findings_of_the_tiny_sweep(tiny_sweep, tmp_path):
    """A claim on a real sweep's records: its failed point has no run to pair with."""
    findings = tmp_path / "sweeps" / "findings"
    findings.mkdir(parents=True)
    (findings / "tiny.yaml").write_text("findings:\n  - above: ['False', 'True']\n")
    text = write_report(tiny_sweep, tmp_path / "out", sweeps_dir=tmp_path / "sweeps")["markdown"].read_text()
    assert "| True | — (row True has no finished run) | 0 | — | — |" in text  # minus the reference row, False
    assert "| False above True | — | — | 0 | — | — | undecided: row True has no finished run |" in text


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_rerun_fills_in_only_the_missing_point(tiny_sweep, tmp_path):
    import shutil

    sweep_dir = tmp_path / "tiny"
    shutil.copytree(tiny_sweep, sweep_dir)
    shutil.rmtree(sweep_dir / "experiment=tiny,fail_for_test=True")  # as if that point never ran
    ok_path = sweep_dir / "experiment=tiny,fail_for_test=False" / "metrics.json"
    record = json.loads(ok_path.read_text())
    del record["config"]  # as written before metrics.json recorded the config: kept, with a warning
    ok_path.write_text(json.dumps(record))
    ok_before = ok_path.read_text()
    result = train("fail_for_test=false,true", f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    # The finished point was skipped (its record is byte for byte the old one), the missing one ran.
    assert (sweep_dir / "experiment=tiny,fail_for_test=False" / "metrics.json").read_text() == ok_before
    assert metrics_of(sweep_dir)["experiment=tiny,fail_for_test=True"]["status"] == "failed"
    assert "skipping" in result.stderr + result.stdout and "cannot be checked" in result.stderr + result.stdout
    assert len(load_runs(sweep_dir)) == 2


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_rerun_redoes_a_finished_point_whose_config_changed(tiny_sweep, tmp_path):
    """A default changed since a point finished (same dir name, other config): it runs again."""
    import shutil

    sweep_dir = tmp_path / "tiny"
    shutil.copytree(tiny_sweep, sweep_dir)
    ok_path = sweep_dir / "experiment=tiny,fail_for_test=False" / "metrics.json"
    record = json.loads(ok_path.read_text())
    lr = record["config"]["optim.lr"]
    assert record["config"]["seed"] == 0 and not [k for k in record["config"] if k.startswith("logger")]  # loggers do not count
    record["config"]["optim.lr"] = 123.0  # as if made when the default lr was 123
    ok_path.write_text(json.dumps(record))
    result = train("fail_for_test=false", f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "re-running" in result.stderr + result.stdout and f"optim.lr: 123.0 -> {lr!r}" in result.stderr + result.stdout
    rerun = json.loads(ok_path.read_text())
    assert rerun["status"] == "ok" and rerun["config"]["optim.lr"] == lr


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_resume_finished_false_reruns_a_finished_point_in_its_own_dir(tiny_sweep, tmp_path):
    import shutil

    sweep_dir = tmp_path / "tiny"
    shutil.copytree(tiny_sweep, sweep_dir)
    ok_path = sweep_dir / "experiment=tiny,fail_for_test=False" / "metrics.json"
    before = ok_path.stat().st_mtime_ns
    result = train("fail_for_test=false", "resume_finished=false", f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "skipping" not in result.stderr + result.stdout
    assert ok_path.stat().st_mtime_ns > before and json.loads(ok_path.read_text())["status"] == "ok"
    # The old run's checkpoints and record are kept as generation 1, so checkpoints/ holds only the new run's.
    point = ok_path.parent
    old_names = {p.name for p in (tiny_sweep / point.name / "checkpoints").iterdir()}
    assert {p.name for p in (point / "checkpoints.previous-1").iterdir()} == old_names
    assert (point / "metrics.previous-1.json").read_text() == (tiny_sweep / point.name / "metrics.json").read_text()
    assert {p.name for p in (point / "checkpoints").iterdir()} == old_names and "last.ckpt" in old_names
    # The switch is not part of the point's name, nor a factor of the report.
    assert {p.name for p in sweep_dir.iterdir() if p.is_dir()} == set(metrics_of(tiny_sweep))
    assert swept_keys(load_runs(sweep_dir)) == ["fail_for_test"]


@pytest.mark.slow  # a multirun sweep in a subprocess
def test_joblib_runs_two_points_in_parallel(tmp_path):
    sweep_dir = tmp_path / "joblib"
    result = train("launcher=joblib", "hydra.launcher.n_jobs=2", "seed=0,1", f"hydra.sweep.dir={sweep_dir}",
                   cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    spans = []
    jobs = sorted(sweep_dir.glob("*seed=*"))
    assert len(jobs) == 2
    for job in jobs:
        assert json.loads((job / "metrics.json").read_text())["status"] == "ok"
        # Start: Hydra writes the job's config before the task runs; end: the final metrics.json.
        spans.append(((job / ".hydra" / "config.yaml").stat().st_mtime, (job / "metrics.json").stat().st_mtime))
    (start_a, end_a), (start_b, end_b) = spans
    assert start_a < end_b and start_b < end_a, f"the two points did not overlap in time: {spans}"


@pytest.mark.slow  # notebook execution over a multirun sweep
def test_notebook_executes_on_the_tiny_sweep(tiny_sweep, tmp_path, monkeypatch):
    notebook = nbformat.read(REPO / "notebooks" / "ablation_results.ipynb", as_version=4)
    monkeypatch.setenv("LARA_SWEEP_DIRS", str(tiny_sweep))
    monkeypatch.setenv("LARA_REPORT_DIR", str(tmp_path / "reports"))
    NotebookClient(notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "".join(o.get("text", "") + str(o.get("data", {}).get("text/markdown", ""))
                      for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs)
    assert "fail_for_test" in outputs and "RuntimeError: fail_for_test" in outputs
    assert (tmp_path / "reports" / "tiny" / "report.png").exists()
    assert summarise(load_runs(tiny_sweep)).num_runs == 2


@pytest.mark.parametrize("path", [p for p in CPU_SWEEPS if "_geometry_free" in p.stem or "_pretrained_residual" in p.stem],
                         ids=lambda p: p.stem)
def test_geometry_free_sweeps_leave_no_bias_at_evaluation(path):
    """The tables of the geometry-free recipe: no azimuth prior at evaluation, in every point."""
    grid = grid_of(path)
    for point in ([f"{k}={v[0]}" for k, v in grid.items()], [f"{k}={v[-1]}" for k, v in grid.items()]):
        cfg = compose_train([f"sweep={path.stem}", *point])
        bias = cfg.azimuth_bias
        assert bias.kappa == 0 or 0 < bias.fade_steps < cfg.trainer.max_steps, (path.name, point)
        assert not bias.learned


SHARING_SWEEPS = [p for p in SWEEPS if OmegaConf.load(p).get("reuse_runs_from")]


@pytest.mark.parametrize("path", SHARING_SWEEPS, ids=lambda p: p.stem)
def test_a_sweep_that_reuses_another_sweeps_runs_has_a_point_of_the_same_config(path):
    """reuse_runs_from names sweeps whose grid, at seed 0, holds a point of exactly this sweep's config
    at some point of seed 0 (lara.training.shared_runs copies only such a run): a default changed on
    one side would otherwise make every point train again, silently."""
    from lara.records import config_changes, result_config

    def configs(sweep: Path) -> dict[str, dict]:
        grid = {k: v for k, v in grid_of(sweep).items() if k != "seed"}
        assert len(grid) == 1, f"{sweep.stem}: one swept key besides the seed"
        (key, values), = grid.items()
        return {f"{key}={v}": result_config(compose_train([f"sweep={sweep.stem}", "seed=0", f"{key}={v}"]))
                for v in values}

    dirs = OmegaConf.load(path).reuse_runs_from
    sources = {Path(d).name for d in dirs}
    assert all(d.startswith(("multirun/", "docs/results/runs/")) for d in dirs), dirs
    mine = configs(path)
    for source in sources:
        theirs = configs(REPO / "sweeps" / f"{source}.yaml")
        same = [(a, b) for a, ca in mine.items() for b, cb in theirs.items() if not config_changes(cb, ca)]
        assert len(same) == 1, f"{path.stem} and {source}: points of one config {same}"
