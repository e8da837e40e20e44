"""W&B workspace views are built without network and read only keys the training logs."""

import pytest
import wandb_workspaces.reports.v2 as wr
from omegaconf import OmegaConf

from helpers import REPO, run_cli
from lara.analysis import dashboard
from lara.analysis.dashboard import (
    DashboardOffline,
    ablation_for,
    build_workspace,
    check_online,
    dashboard_metrics,
    known_sweeps,
    panel_metric_keys,
)
from lara.training.metrics import IMAGE_KEY, LOGGED_METRICS, band_name

SWEEPS = REPO / "sweeps"
BANDS = [tuple(b) for b in OmegaConf.load(REPO / "conf" / "train.yaml").metrics.distance_bands]


def band_keys(split: str) -> set[str]:
    return {f"{split}/{band_name(lo, hi)}" for lo, hi in BANDS}


def test_dashboard_reads_only_logged_metrics():
    logged = set(LOGGED_METRICS) | band_keys("val")
    assert set(dashboard_metrics(BANDS)) <= logged
    # The headline metrics are all on the dashboard.
    assert {"val/iou", "val/iou_vis40", "test/iou", "train/loss"} <= set(dashboard_metrics(BANDS))


@pytest.mark.parametrize("sweep", known_sweeps())
def test_workspace_sections_and_panel_keys(sweep):
    workspace = build_workspace(sweep, entity="someone", project="lara-lab", distance_bands=BANDS)
    names = [s.name for s in workspace.sections]
    assert len(names) == 5 and all(n.startswith(f"{sweep}: ") for n in names)
    assert any("IoU during training" in n for n in names) and any("parallel coordinates" in n for n in names)
    assert panel_metric_keys(workspace) == set(LOGGED_METRICS) | band_keys("val") | {IMAGE_KEY}
    panels = [p for s in workspace.sections for p in s.panels]
    key = ablation_for(sweep).key
    # Curves and bars group runs by the swept key (mean over seeds).
    for panel in panels:
        if isinstance(panel, (wr.LinePlot, wr.BarPlot)):
            assert panel.groupby.name == key and panel.groupby_aggfunc == "mean"
    assert sum(isinstance(p, wr.ParallelCoordinatesPlot) for p in panels) == 1
    assert any(isinstance(p, wr.MediaBrowser) and p.media_keys == [IMAGE_KEY] for p in panels)
    # Only this sweep's runs: W&B group = sweep name.
    spec = workspace._to_model().model_dump(by_alias=True, exclude_none=True)
    runset = spec["spec"]["section"]["runSets"][0]
    assert runset["filters"]["filters"][0]["key"] == {"section": "run", "name": "group"}
    assert runset["filters"]["filters"][0]["value"] == sweep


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
    assert len(known_sweeps()) == 14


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
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/.netrc
    with pytest.raises(DashboardOffline, match="wandb login"):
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
