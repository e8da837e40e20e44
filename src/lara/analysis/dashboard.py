"""W&B dashboards as code: one saved workspace view per ablation sweep (wandb-workspaces).

What the training logs and this file relies on (lara.training.build / metrics):
- runs are grouped by `sweep_name` (W&B group) and tagged `input_emb=<choice>`, `N=<n>`, ...;
- the run config holds the resolved Hydra config under `config` and the group choices under
  `choices` (so `choices.input_emb` is "rays", `config.latents.N` is 64);
- `val/iou` and `val/iou_vis40` are defined with summary max, so bar charts over runs show the
  best IoU of each run; `val/bev_examples` is the cameras + ground truth + prediction image.

Each workspace has one section per view of the ablation: IoU against step grouped by the swept
key (mean over seeds, std band), best IoU by the swept key (bars, mean over seeds), a
parallel-coordinates panel (swept key, seed -> IoU), the BEV example images, and the losses.
Building the object needs no network; saving it does, and fails fast with a clear message.
"""

from __future__ import annotations

import netrc
import os
import socket
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import wandb_workspaces.reports.v2 as wr
import wandb_workspaces.workspaces as ws
from omegaconf import OmegaConf
from wandb_workspaces import expr

from lara.training.metrics import IMAGE_KEY, band_name


REPO = Path(__file__).resolve().parents[3]
SWEEPS_DIR = REPO / "sweeps"
CONF_DIR = REPO / "conf"
SEED_KEY = "seed"
LABELS = {
    "experiment": "setting and visibility",
    "input_emb": "input embedding",
    "query": "query embedding",
    "latents.N": "number of latents N",
    "latents.M": "latent width M",
    "latents.L": "self-attention layers L",
    "data.min_visibility": "minimum visibility token",
}


@dataclass(frozen=True)
class Ablation:
    key: str  # W&B config path of the swept value
    label: str  # axis / section title
    numeric: bool  # N, M, L: ordered values


def known_sweeps(sweeps_dir: Path = SWEEPS_DIR) -> list[str]:
    return sorted(p.stem for p in Path(sweeps_dir).glob("*.yaml"))


def ablation_for(sweep: str, sweeps_dir: Path = SWEEPS_DIR) -> Ablation:
    """What a sweep varies, read from its file in sweeps/ (the one source of the grid).

    A config group (input_emb=rays) is found in the W&B config under `choices`, a plain key
    (latents.N=64) under `config`, as lara.training.build logs them.
    """
    path = Path(sweeps_dir) / f"{sweep}.yaml"
    if not path.exists():
        raise ValueError(f"unknown sweep {sweep!r}: no {path} (known sweeps: {', '.join(known_sweeps(sweeps_dir))})")
    params = OmegaConf.load(path).hydra.sweeper.params
    swept = {k: str(v).split(",") for k, v in params.items() if k != SEED_KEY and len(str(v).split(",")) > 1}
    if len(swept) != 1:
        raise ValueError(f"{path}: hydra.sweeper.params must sweep exactly one key besides {SEED_KEY}, "
                         f"got {sorted(swept)}")
    (key, values), = swept.items()
    in_wandb = f"choices.{key}" if (CONF_DIR / key).is_dir() else f"config.{key}"
    numeric = all(v.strip().lstrip("-").isdigit() for v in values) and key.startswith("latents.")
    return Ablation(in_wandb, LABELS.get(key, key), numeric)


def iou_metrics(split: str = "val", distance_bands=((0, 10), (10, 20), (20, 36))) -> list[str]:
    """The IoU keys the training logs for one split: all vehicles, vis > 40 %, per distance band."""
    return [f"{split}/iou", f"{split}/iou_vis40"] + [f"{split}/{band_name(lo, hi)}" for lo, hi in distance_bands]


def dashboard_metrics(distance_bands=((0, 10), (10, 20), (20, 36))) -> list[str]:
    """Every scalar key a panel of the dashboard reads (checked against LOGGED_METRICS in the tests)."""
    return ["train/loss", "val/loss", *iou_metrics("val", distance_bands), "test/iou", "test/iou_vis40"]


def build_workspace(sweep: str, entity: str, project: str,
                    distance_bands=((0, 10), (10, 20), (20, 36))) -> ws.Workspace:
    """The saved view for one sweep: only its runs (W&B group = sweep name), grouped by the swept key."""
    ablation = ablation_for(sweep)
    group = wr.Config(ablation.key)
    by_key = dict(groupby=group, groupby_aggfunc="mean", groupby_rangefunc="stddev")
    bands = iou_metrics("val", distance_bands)[2:]
    best_panels = [
        # Bars read the run summary, which is the max over validations (define_metric).
        wr.BarPlot(title=f"best val/iou by {ablation.label}", metrics=["val/iou"], orientation="v", **by_key),
        wr.BarPlot(title=f"best val/iou_vis40 by {ablation.label}", metrics=["val/iou_vis40"],
                   orientation="v", **by_key),
        wr.BarPlot(title="test IoU (best checkpoint)", metrics=["test/iou", "test/iou_vis40"],
                   orientation="v", **by_key),
        wr.ScalarChart(title="best val/iou, mean over the visible runs", metric="val/iou", groupby_aggfunc="mean"),
    ]
    if ablation.numeric:
        # Fig. 3 view: one dot per run, best IoU against N (M, L) on a log axis.
        best_panels.insert(0, wr.ScatterPlot(title=f"best val/iou against {ablation.label}",
                                             x=wr.Config(ablation.key), y=wr.SummaryMetric("val/iou"),
                                             log_x=True, running_ymean=True))
    sections = [
        ws.Section(
            name=f"{sweep}: IoU during training, by {ablation.label}",
            panels=[
                wr.LinePlot(title="val/iou (mean ± std over seeds)", x="Step", y=["val/iou"], **by_key),
                wr.LinePlot(title="val/iou_vis40 (mean ± std over seeds)", x="Step", y=["val/iou_vis40"], **by_key),
            ],
            is_open=True,
        ),
        ws.Section(name=f"{sweep}: best IoU by {ablation.label}", panels=best_panels, is_open=True),
        ws.Section(
            name=f"{sweep}: parallel coordinates",
            panels=[
                wr.ParallelCoordinatesPlot(
                    title=f"{ablation.label}, seed -> IoU",
                    columns=[
                        wr.ParallelCoordinatesPlotColumn(metric=wr.Config(ablation.key),
                                                         display_name=ablation.label),
                        wr.ParallelCoordinatesPlotColumn(metric=wr.Config(f"config.{SEED_KEY}"), display_name="seed"),
                        wr.ParallelCoordinatesPlotColumn(metric=wr.SummaryMetric("val/iou")),
                        wr.ParallelCoordinatesPlotColumn(metric=wr.SummaryMetric("val/iou_vis40")),
                    ],
                ),
            ],
            is_open=True,
        ),
        ws.Section(
            name=f"{sweep}: BEV examples (cameras, ground truth, prediction)",
            panels=[wr.MediaBrowser(title=IMAGE_KEY, media_keys=[IMAGE_KEY], num_columns=2)],
            is_open=True,
        ),
        ws.Section(
            name=f"{sweep}: IoU by distance and losses",
            panels=[
                wr.BarPlot(title=f"best IoU per distance band by {ablation.label}", metrics=bands,
                           orientation="v", **by_key),
                wr.LinePlot(title="losses", x="Step", y=["train/loss", "val/loss"], **by_key),
            ],
            is_open=False,
        ),
    ]
    return ws.Workspace(
        name=f"LaRa ablation: {sweep}",
        entity=entity,
        project=project,
        sections=sections,
        settings=ws.WorkspaceSettings(max_runs=100),  # a sweep has (choices x seeds) runs, more than 10
        runset_settings=ws.RunsetSettings(
            filters=expr.And(expr.Metric("group") == sweep),
            groupby=[expr.Config(ablation.key)],
        ),
    )


def panel_metric_keys(workspace: ws.Workspace) -> set[str]:
    """Every logged key the workspace's panels read (line/bar y, scalar, media keys)."""
    keys: set[str] = set()
    for section in workspace.sections:
        for panel in section.panels:
            if isinstance(panel, wr.LinePlot):
                keys.update(str(y) for y in panel.y)
            elif isinstance(panel, wr.BarPlot):
                keys.update(str(m) for m in panel.metrics)
            elif isinstance(panel, wr.ScalarChart):
                keys.add(str(panel.metric))
            elif isinstance(panel, wr.ScatterPlot):
                keys.add(panel.y.name)
            elif isinstance(panel, wr.MediaBrowser):
                keys.update(panel.media_keys)
    return keys


class DashboardOffline(RuntimeError):
    """Saving a workspace needs a W&B login and the network."""


def check_online(timeout_s: float = 3.0) -> None:
    """Fail fast, before building anything, when the W&B server cannot be used."""
    hint = ("runs logged offline stay in <run dir>/wandb/offline-run-*; upload them with "
            "`wandb sync <dir>` on a machine with network, then run `python src/dashboard.py` there")
    if os.environ.get("WANDB_MODE", "").lower() in ("offline", "disabled", "dryrun"):
        raise DashboardOffline(f"WANDB_MODE={os.environ['WANDB_MODE']}: dashboards are saved to the W&B server; {hint}")
    base_url = os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")
    host = urlparse(base_url).hostname or base_url
    if not os.environ.get("WANDB_API_KEY"):
        try:
            has_key = netrc.netrc().authenticators(host) is not None
        except (FileNotFoundError, netrc.NetrcParseError):
            has_key = False
        if not has_key:
            raise DashboardOffline(f"no W&B API key for {host} (WANDB_API_KEY unset, none in ~/.netrc): "
                                   f"run `wandb login` first; {hint}")
    port = urlparse(base_url).port or (443 if base_url.startswith("https") else 80)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as err:
        raise DashboardOffline(f"cannot reach the W&B server {host}:{port} ({err}); {hint}") from err


def save_workspaces(sweeps: list[str], entity: str, project: str) -> list[str]:
    """Build and save one view per sweep; returns their URLs."""
    check_online()
    urls = []
    for sweep in sweeps:
        workspace = build_workspace(sweep, entity, project).save()
        urls.append(workspace.url)
    return urls
