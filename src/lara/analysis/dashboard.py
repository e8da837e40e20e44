"""W&B dashboards as code: one saved workspace view per ablation sweep (wandb-workspaces).

What the training logs and this file relies on (lara.training.build / callbacks / metrics):
- runs are grouped by `sweep_name` (W&B group), named by their sweep point (`input_emb=rays,seed=0`)
  and tagged `input_emb=<choice>`, `N=<n>`, ...;
- the run config holds the resolved Hydra config under `config` and the group choices under
  `choices` (so `choices.input_emb` is "rays", `config.latents.N` is 64);
- curves (history) are logged against `trainer/global_step`; the summary holds plain
  `best/val/<iou key>` (the validation with the best val/iou, as `best` in metrics.json) and the
  test IoUs of the best checkpoint (`test/...`); `val/bev_examples` is the titled cameras + ground
  truth + prediction picture, `val/bev_masks` the BEV with toggleable masks.

Each workspace has one section per view of the ablation: IoU against step grouped by the swept
key (mean over seeds, std band), best IoU by the swept key (bars, mean over seeds), a
parallel-coordinates panel (swept key, seed -> IoU), the BEV example images, the IoU per
distance band (bands read from the sweep's config) and the losses and learning rate. Only the
sweep's finished runs are shown. Building the object needs no network; saving it does, and
fails fast with a clear message. Saving again updates the sweep's view (a stable view name).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import os
import socket
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import wandb_workspaces.reports.v2 as wr
import wandb_workspaces.workspaces as ws
from omegaconf import OmegaConf
from wandb_workspaces import expr

from lara.analysis.runs import SEED_KEY, sweep_grid
from lara.paths import CONF_DIR, REPO, SWEEPS_DIR
from lara.records import BEST_PREFIX, IMAGE_KEY, MASKS_KEY, band_name


STEP_KEY = "trainer/global_step"  # Lightning's WandbLogger logs it with every row
LR_KEY = "lr-AdamW"  # LearningRateMonitor's name: lr-<optimizer class>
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
    """The sweeps with a dashboard: those that vary one key besides the seed. A screening of two
    factors (geometry_free_search_cpu: recipe x input_emb) is read with src/report.py instead."""
    paths = sorted(Path(sweeps_dir).glob("*.yaml"))
    return [p.stem for p in paths if sum(len(v) > 1 for k, v in sweep_grid(p.stem, sweeps_dir).items() if k != SEED_KEY) == 1]


@functools.lru_cache(maxsize=None)  # composing every point takes a while; the files do not change
def sweep_distance_bands(sweep: str, conf_dir: Path = CONF_DIR) -> tuple[tuple[float, float], ...]:
    """metrics.distance_bands of the sweep's points, as train.py composes them (`sweep=<name>`
    and each value of the swept keys; seeds do not change it). Points with other bands (one
    experiment per point) add theirs, in order."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    grid = {k: v for k, v in sweep_grid(sweep).items() if k != SEED_KEY}
    points = [[f"{k}={v}" for k, v in zip(grid, values)] for values in itertools.product(*grid.values())]
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    bands: list[tuple[float, float]] = []
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        for point in points:
            cfg = compose(config_name="train", overrides=[f"sweep={sweep}", *point])
            for lo, hi in OmegaConf.to_container(cfg.metrics.distance_bands):
                if (float(lo), float(hi)) not in bands:
                    bands.append((float(lo), float(hi)))
    return tuple(bands)


def ablation_for(sweep: str, sweeps_dir: Path = SWEEPS_DIR) -> Ablation:
    """What a sweep varies, read from its file in sweeps/ (the one source of the grid).

    A config group (input_emb=rays) is found in the W&B config under `choices`, a plain key
    (latents.N=64) under `config`, as lara.training.build logs them.
    """
    path = Path(sweeps_dir) / f"{sweep}.yaml"
    swept = {k: v for k, v in sweep_grid(sweep, sweeps_dir).items() if k != SEED_KEY and len(v) > 1}
    if len(swept) != 1:
        raise ValueError(f"{path}: hydra.sweeper.params must sweep exactly one key besides {SEED_KEY}, "
                         f"got {sorted(swept)}")
    (key, values), = swept.items()
    in_wandb = f"choices.{key}" if (CONF_DIR / key).is_dir() else f"config.{key}"
    numeric = all(v.strip().lstrip("-").isdigit() for v in values) and key.startswith("latents.")
    return Ablation(in_wandb, LABELS.get(key, key), numeric)


def best_key(key: str) -> str:
    """The summary key of a logged IoU at the best validation (lara.training.callbacks)."""
    return f"{BEST_PREFIX}{key}"


def iou_metrics(split: str = "val", distance_bands=()) -> list[str]:
    """The IoU keys the training logs for one split: all vehicles, vis > 40 %, per distance band."""
    return [f"{split}/iou", f"{split}/iou_vis40"] + [f"{split}/{band_name(lo, hi)}" for lo, hi in distance_bands]


def build_workspace(sweep: str, entity: str, project: str, distance_bands=None) -> ws.Workspace:
    """The saved view for one sweep: its finished runs (W&B group = sweep name), grouped by the
    swept key. distance_bands: None = the sweep's (sweep_distance_bands)."""
    ablation = ablation_for(sweep)
    bands = sweep_distance_bands(sweep) if distance_bands is None else [tuple(b) for b in distance_bands]
    group = wr.Config(ablation.key)
    by_key = dict(groupby=group, groupby_aggfunc="mean", groupby_rangefunc="stddev")
    best_iou, best_vis40 = best_key("val/iou"), best_key("val/iou_vis40")
    best_bands = [best_key(k) for k in iou_metrics("val", bands)[2:]]
    best_panels = [
        wr.BarPlot(title=f"best val/iou by {ablation.label}", metrics=[best_iou], orientation="v", **by_key),
        wr.BarPlot(title=f"best val/iou_vis40 by {ablation.label}", metrics=[best_vis40], orientation="v", **by_key),
        wr.BarPlot(title="test IoU (best checkpoint)", metrics=["test/iou", "test/iou_vis40"],
                   orientation="v", **by_key),
        wr.ScalarChart(title="best val/iou, mean over the visible runs", metric=best_iou, groupby_aggfunc="mean"),
    ]
    if ablation.numeric:
        # Fig. 3 view: one dot per run, best IoU against N (M, L) on a log axis.
        best_panels.insert(0, wr.ScatterPlot(title=f"best val/iou against {ablation.label}",
                                             x=wr.Config(ablation.key), y=wr.SummaryMetric(best_iou),
                                             log_x=True, running_ymean=True))
    sections = [
        ws.Section(
            name=f"{sweep}: IoU during training, by {ablation.label}",
            panels=[
                wr.LinePlot(title="val/iou (mean ± std over seeds)", x=STEP_KEY, y=["val/iou"], **by_key),
                wr.LinePlot(title="val/iou_vis40 (mean ± std over seeds)", x=STEP_KEY, y=["val/iou_vis40"], **by_key),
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
                        wr.ParallelCoordinatesPlotColumn(metric=wr.SummaryMetric(best_iou)),
                        wr.ParallelCoordinatesPlotColumn(metric=wr.SummaryMetric(best_vis40)),
                    ],
                ),
            ],
            is_open=True,
        ),
        ws.Section(
            name=f"{sweep}: BEV examples (cameras, ground truth, prediction; masks to toggle)",
            panels=[wr.MediaBrowser(title=key, media_keys=[key], num_columns=2) for key in (IMAGE_KEY, MASKS_KEY)],
            is_open=True,
        ),
        ws.Section(
            name=f"{sweep}: IoU by distance, losses and learning rate",
            panels=[
                wr.BarPlot(title=f"best IoU per distance band by {ablation.label} "
                                 f"({', '.join(f'{lo:g}-{hi:g} m' for lo, hi in bands)})",
                           metrics=best_bands, orientation="v", **by_key),
                wr.LinePlot(title="losses", x=STEP_KEY, y=["train/loss", "val/loss"], **by_key),
                wr.LinePlot(title="learning rate", x=STEP_KEY, y=[LR_KEY], **by_key),
            ],
            is_open=False,
        ),
    ]
    workspace = ws.Workspace(
        name=f"LaRa ablation: {sweep}",
        entity=entity,
        project=project,
        sections=sections,
        settings=ws.WorkspaceSettings(max_runs=100),  # a sweep has (choices x seeds) runs, more than 10
        runset_settings=ws.RunsetSettings(
            filters=expr.And(expr.Metric("group") == sweep, expr.Metric("State") == "finished"),
            groupby=[expr.Config(ablation.key)],
        ),
    )
    workspace._internal_name = view_name(sweep)  # save() upserts this view (wandb_workspaces)
    return workspace


def view_name(sweep: str) -> str:
    """The stable internal name of a sweep's view, in wandb_workspaces' `nw-<id>-v` form."""
    return f"nw-{hashlib.sha1(f'lara-lab:{sweep}'.encode()).hexdigest()[:11]}-v"


def panel_keys(workspace: ws.Workspace) -> dict[str, set[str]]:
    """What the workspace's panels read: `history` keys (curves, media), their `x` axes and
    `summary` keys (bars, scalars, scatter and parallel-coordinates columns)."""
    keys = {"history": set(), "x": set(), "summary": set()}
    for section in workspace.sections:
        for panel in section.panels:
            if isinstance(panel, wr.LinePlot):
                keys["history"].update(str(y) for y in panel.y)
                keys["x"].add(str(panel.x))
            elif isinstance(panel, wr.BarPlot):
                keys["summary"].update(str(m) for m in panel.metrics)
            elif isinstance(panel, wr.ScalarChart):
                keys["summary"].add(str(panel.metric))
            elif isinstance(panel, wr.ScatterPlot):
                keys["summary"].add(panel.y.name)
            elif isinstance(panel, wr.ParallelCoordinatesPlot):
                keys["summary"].update(c.metric.name for c in panel.columns if isinstance(c.metric, wr.SummaryMetric))
            elif isinstance(panel, wr.MediaBrowser):
                keys["history"].update(panel.media_keys)
    return keys


class DashboardOffline(RuntimeError):
    """Saving a workspace needs a W&B login and the network."""


def check_online(timeout_s: float = 3.0) -> None:
    """Fail fast, before building anything, when the W&B server cannot be used.

    The API key is looked up, and checked with the server, by wandb.login (WANDB_API_KEY, the
    wandb settings files, ~/.netrc, as `wandb login` stores it), never by prompting.
    """
    import wandb
    from wandb.errors import AuthenticationError

    hint = ("runs logged offline stay in <run dir>/wandb/offline-run-*; upload them with "
            "`wandb sync <dir>` on a machine with network, then run `python src/dashboard.py` there")
    if os.environ.get("WANDB_MODE", "").lower() in ("offline", "disabled", "dryrun"):
        raise DashboardOffline(f"WANDB_MODE={os.environ['WANDB_MODE']}: dashboards are saved to the W&B server; {hint}")
    base_url = wandb.setup().settings.base_url
    if not wandb.login(prompt=False, verify=False):
        raise DashboardOffline(f"no W&B API key for {base_url}: run `wandb login` first; {hint}")
    host = urlparse(base_url).hostname or base_url
    port = urlparse(base_url).port or (443 if base_url.startswith("https") else 80)
    try:  # a quick look first: wandb's own check waits for its HTTP timeout
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as err:
        raise DashboardOffline(f"cannot reach the W&B server {host}:{port} ({err}); {hint}") from err
    try:
        wandb.login(prompt=False, verify=True)
    except AuthenticationError as err:
        raise DashboardOffline(f"the W&B server {base_url} did not accept the API key ({err}); "
                               f"run `wandb login --relogin`") from err


def save_workspace(workspace: ws.Workspace) -> ws.Workspace:
    """Save a view, updating the project's view of the same (stable) name if there is one.

    The existing view is read through its URL (wandb_workspaces' Workspace.from_url); its id makes
    the save an update, and its last-update time is the one the server checks before it lets a
    save overwrite a view (this view is ours, regenerated from the sweep: overwriting is the intent).
    """
    try:
        existing = ws.Workspace.from_url(workspace.url)
    except ValueError:  # "Workspace ... not found": the first save creates it
        existing = None
    if existing is not None:
        workspace._internal_id = existing._internal_id
        workspace._internal_updated_at = existing._internal_updated_at
    return workspace.save()


def save_workspaces(sweeps: list[str], entity: str, project: str) -> list[str]:
    """Build and save one view per sweep; returns their URLs."""
    check_online()
    return [save_workspace(build_workspace(sweep, entity, project)).url for sweep in sweeps]
