"""W&B workspace views are built without network and read only keys the training logs."""

import pytest
import wandb_workspaces.reports.v2 as wr
from omegaconf import OmegaConf

from helpers import REPO, run_cli
from lara.analysis import dashboard
from lara.analysis.dashboard import (
    STEP_KEY,
    DashboardOffline,
    ablation_for,
    build_workspace,
    check_online,
    known_sweeps,
    panel_keys,
    sweep_distance_bands,
    view_name,
)
from lara.records import IMAGE_KEY, MASKS_KEY, band_name

SWEEPS = REPO / "sweeps"


@pytest.mark.parametrize("sweep", known_sweeps())
def test_workspace_sections_and_panel_keys(sweep):
    workspace = build_workspace(sweep, entity="someone", project="lara-lab")
    names = [s.name for s in workspace.sections]
    assert len(names) == 5 and all(n.startswith(f"{sweep}: ") for n in names)
    assert any("IoU during training" in n for n in names) and any("parallel coordinates" in n for n in names)
    keys = panel_keys(workspace)
    bands = {f"best/val/{band_name(lo, hi)}" for lo, hi in sweep_distance_bands(sweep)}
    # Over runs, panels read plain summary keys: the best validation and the test of its checkpoint.
    assert keys["summary"] == {"best/val/iou", "best/val/iou_vis40", "test/iou", "test/iou_vis40"} | bands
    assert keys["history"] == {"val/iou", "val/iou_vis40", "train/loss", "val/loss", "lr-AdamW", IMAGE_KEY, MASKS_KEY}
    assert keys["x"] == {STEP_KEY}  # Lightning's step, not W&B's count of log calls
    panels = [p for s in workspace.sections for p in s.panels]
    key = ablation_for(sweep).key
    # Curves and bars group runs by the swept key (mean over seeds).
    for panel in panels:
        if isinstance(panel, (wr.LinePlot, wr.BarPlot)):
            assert panel.groupby.name == key and panel.groupby_aggfunc == "mean"
    assert sum(isinstance(p, wr.ParallelCoordinatesPlot) for p in panels) == 1
    assert {k for p in panels if isinstance(p, wr.MediaBrowser) for k in p.media_keys} == {IMAGE_KEY, MASKS_KEY}
    # Only this sweep's finished runs: W&B group = sweep name, state finished.
    spec = workspace._to_model().model_dump(by_alias=True, exclude_none=True)
    runset = spec["spec"]["section"]["runSets"][0]
    filters = {(f["key"]["name"], f["value"]) for f in runset["filters"]["filters"]}
    assert filters == {("group", sweep), ("state", "finished")}


def test_distance_bands_come_from_the_sweep_config():
    # The paper experiments log 0-20 / 20-35 / 35-50 m (setting 1, 100 m x 50 m, adds 35-56 m);
    # the CPU twins the default bands of conf/train.yaml.
    assert sweep_distance_bands("input_embeddings") == ((0, 20), (20, 35), (35, 50))
    assert (35, 56) in sweep_distance_bands("settings_visibility")
    default = tuple(tuple(map(float, b)) for b in OmegaConf.load(REPO / "conf" / "train.yaml").metrics.distance_bands)
    assert sweep_distance_bands("input_embeddings_cpu") == default
    keys = panel_keys(build_workspace("sensitivity_N", "e", "p"))["summary"]
    assert {"best/val/iou_0_20m", "best/val/iou_20_35m", "best/val/iou_35_50m"} <= keys
    assert not any(k.endswith("_0_10m") for k in keys)


def test_saving_again_updates_the_view_of_that_name(monkeypatch):
    """A fake W&B server behind wandb_workspaces' API calls: the second save of a sweep's view
    updates it (its id, and the last-update time the server checks), no duplicate."""
    from wandb_workspaces.workspaces import _api, internal

    server = []  # the project's views: dicts with name, id, display name, spec, updated

    def fetch_view(entity, project, name):
        found = [v for v in server if v["name"] == name]
        if not found:
            raise ValueError(f"Workspace `{name}` not found in project `{project}`")
        v = found[0]
        return internal.View(entity=entity, project=project, display_name=v["display"], name=name, id=v["id"],
                             spec=v["spec"], updated_at=v["updated"])

    def upsert(view):
        if view.id:  # an update of the view with this id, refused unless the save read its last update
            (stored,) = [v for v in server if v["id"] == view.id]
            assert view.updated_at == stored["updated"], "the server would refuse this save as a conflict"
            stored.update(spec=view.spec, display=view.display_name, updated=f"t{int(stored['updated'][1:]) + 1}")
        else:  # a new view (the server does not merge by name)
            server.append({"name": view.name, "id": f"id{len(server)}", "display": view.display_name,
                           "spec": view.spec, "updated": "t0"})
            stored = server[-1]
        return {"upsertView": {"view": {"name": view.name, "id": stored["id"], "updatedAt": stored["updated"]}}}

    monkeypatch.setattr(_api, "app_url", lambda: "https://w")
    monkeypatch.setattr(_api, "fetch_view", fetch_view)
    monkeypatch.setattr(_api, "upsert_view2", upsert)
    for _ in range(3):
        dashboard.save_workspace(build_workspace("sensitivity_L_cpu", "e", "p"))
    dashboard.save_workspace(build_workspace("sensitivity_M_cpu", "e", "p"))
    assert [v["display"] for v in server] == ["LaRa ablation: sensitivity_L_cpu", "LaRa ablation: sensitivity_M_cpu"]
    assert server[0]["name"] == view_name("sensitivity_L_cpu") != view_name("sensitivity_M_cpu")
    assert server[0]["updated"] == "t2"  # created, then updated twice


def test_numeric_sweeps_get_a_scatter_against_the_key():
    panels = [p for s in build_workspace("sensitivity_N", "e", "p").sections for p in s.panels]
    scatter = [p for p in panels if isinstance(p, wr.ScatterPlot)]
    assert len(scatter) == 1 and scatter[0].x.name == "config.latents.N"
    categorical = [p for s in build_workspace("input_embeddings", "e", "p").sections for p in s.panels]
    assert not any(isinstance(p, wr.ScatterPlot) for p in categorical)


def test_swept_key_is_read_from_the_sweep_file():
    # Config groups are logged under `choices`, plain keys under `config` (lara.training.build).
    assert ablation_for("input_embeddings").key == "choices.input_emb"
    assert ablation_for("query_embeddings_cpu").key == "choices.query"
    assert ablation_for("settings_visibility").key == "choices.experiment"
    assert ablation_for("settings_visibility_cpu").key == "config.data.min_visibility"
    n = ablation_for("sensitivity_N_cpu")
    assert n.key == "config.latents.N" and n.numeric
    assert ablation_for("trainability_cpu").key == "choices.trainability"
    assert ablation_for("azimuth_fade_cpu").key == "choices.input_emb"  # the seed comes first in its grid
    assert len(known_sweeps()) == len(list(SWEEPS.glob("*.yaml"))) - 1  # all but the screening below
    # A two-factor screening has no one-factor dashboard: left out of the known sweeps, and a clear error.
    assert "geometry_free_search_cpu" not in known_sweeps() and (SWEEPS / "geometry_free_search_cpu.yaml").exists()
    with pytest.raises(ValueError, match=r"exactly one key besides seed, got \['input_emb', 'trainability'\]"):
        ablation_for("geometry_free_search_cpu")


def test_unknown_sweep_is_refused_by_name():
    with pytest.raises(ValueError, match="'latents_K'.*input_embeddings"):
        ablation_for("latents_K")


def test_sweep_file_with_two_swept_keys_is_refused(tmp_path):
    (tmp_path / "two.yaml").write_text("hydra: {sweeper: {params: {latents.N: '1,2', latents.M: '3,4', seed: '0,1'}}}")
    with pytest.raises(ValueError, match="exactly one key.*latents.M"):
        ablation_for("two", sweeps_dir=tmp_path)


def test_offline_fails_fast_with_the_sync_hint(monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    with pytest.raises(DashboardOffline, match="wandb sync"):
        check_online()
    monkeypatch.delenv("WANDB_MODE")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/.netrc, no wandb settings
    monkeypatch.setenv("NETRC", "/nonexistent/.netrc")
    with pytest.raises(DashboardOffline, match="no W&B API key.*wandb login"):
        check_online()


def test_unreachable_server_fails_fast(monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    monkeypatch.setenv("WANDB_BASE_URL", "http://127.0.0.1:9")  # discard port: nothing listens
    with pytest.raises(DashboardOffline, match="cannot reach"):
        dashboard.save_workspaces(["input_embeddings"], "e", "p")


@pytest.mark.slow  # subprocess CLI run
def test_cli_offline_exits_2_with_a_clear_message(tmp_path):
    result = run_cli(["--entity", "me", "--sweep", "query_embeddings"], tmp_path, script="dashboard.py",
                     check=False, wandb_mode="offline")
    assert result.returncode == 2
    assert "dashboard: WANDB_MODE=offline" in result.stderr and "wandb sync" in result.stderr


@pytest.mark.slow  # subprocess CLI run
def test_cli_dry_run_prints_the_view_without_network(tmp_path):
    result = run_cli(["--entity", "me", "--sweep", "sensitivity_L_cpu", "--dry-run"], tmp_path,
                     script="dashboard.py", wandb_mode="offline")
    assert '"displayName": "LaRa ablation: sensitivity_L_cpu"' in result.stdout
    assert "config.value.latents.L" in result.stdout
