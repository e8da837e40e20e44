"""The attention study of one checkpoint, behind src/attention.py and notebooks/attention_study.ipynb.

    python src/attention.py ckpt_path=<file> [split=val num_samples=50 latent=10 head=5]

The model is rebuilt from the config stored in the checkpoint (as src/eval.py does) and run on
the split with `return_attention=True`. Written to `out_dir`:

    attention.json                     MSE on overlaps over the split (or its first num_samples),
                                       per camera pair, with the paper's numbers beside it
    sample<k>/reprojection.png         latent `latent`, head `head` over the six images
    sample<k>/polar.png                (latent, head), (latent, mean of heads), (mean of latents, head)
    sample<k>/polar_heads.png          one plot per head, averaged over latents
    sample<k>/polar_latents.png        one plot per latent, averaged over heads

for the first `num_plot_samples` samples. The maths is in lara.evaluation.attention_metrics.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from lara.evaluation.attention_metrics import (
    attention_overlay,
    azimuth_bins,
    column_azimuths,
    directional_intensity,
    neighbour_pairs,
    overlap_mse,
    peak_normalised,
    polar_figure,
)
from lara.analysis.paper import PAPER_MSE_ON_OVERLAPS
from lara.model_keys import option_targets
from lara.model.lara import LaRa
from lara.evaluation.evaluate_checkpoint import checkpoint_config, load_weights
from lara.training.build import build_datamodule, build_module
from lara.training.checkpoints import load_checkpoint

log = logging.getLogger(__name__)

ATTENTION_KEY = "model.encoder_block.attn.to_q.weight"  # the input cross-attention the study reads


def check_index(key: str, value: int, size: int, size_key: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < size:
        raise ValueError(f"{key}={value!r} is out of range: the model has {size_key}={size} (valid {key}: 0..{size - 1})")
    return value


def trained_cameras(ckpt_path, ckpt: dict) -> tuple[str, ...] | None:
    """The cameras the checkpoint's model was trained on, from its own data config.

    None when that data config cannot be rebuilt here (e.g. a nuScenes dataroot on another
    machine) and names no camera list.
    """
    cfg = checkpoint_config(ckpt_path, ckpt)
    try:
        return tuple(build_datamodule(cfg).cameras)
    except Exception:  # the training data is not reachable from this machine
        cameras = cfg.data.get("cameras")
        return None if cameras is None else tuple(cameras)


def input_embedding_name(run_cfg, choices: dict) -> str:
    """The training run's input_emb choice (e.g. rays, cam_idx_fourier), or one read off its config."""
    if choices.get("input_emb"):
        return str(choices["input_emb"])
    emb = run_cfg.input_emb
    if emb.get("parts"):
        return "_".join(emb.parts)
    target = str(emb._target_)
    return next((name for name, t in option_targets("input_emb").items() if t == target), target.rsplit(".", 1)[-1])


def checkpoint_input_embedding(ckpt_path) -> str:
    """The input embedding a checkpoint was trained with (its name in conf/input_emb/)."""
    ckpt_path, ckpt = load_checkpoint(ckpt_path)
    return input_embedding_name(checkpoint_config(ckpt_path, ckpt), dict(ckpt.get("lara_choices") or {}))


WEIGHTS = ("trained", "initial")  # the checkpoint's weights, or those its run started from (step 0)


def load_attention_model(ckpt_path, *, data=None, grid=None, data_updates=None, weights: str = "trained"):
    """(checkpoint path, run config, group choices, datamodule, LaRa in eval mode) for the study.

    weights="initial" gives the run's model before its first step instead of the checkpoint's: the
    same config seeded and built as src/train.py built it (lara.training.fit.build), its pretrained
    encoder (trainability=pretrained_encoder) loaded again from the cache. Bad input fails here with
    the key named: not a readable checkpoint, no LaRa input cross-attention in its weights, a data
    config without the cameras the model was trained on.
    """
    if weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {list(WEIGHTS)}, got {weights!r}")
    ckpt_path, ckpt = load_checkpoint(ckpt_path)
    if ATTENTION_KEY not in ckpt["state_dict"]:
        keys = sorted(ckpt["state_dict"])
        raise ValueError(
            f"ckpt_path: {ckpt_path} has no LaRa input cross-attention to show (no {ATTENTION_KEY!r} in its "
            f"state_dict; first keys: {keys[:4]}): use a checkpoint written by src/train.py"
        )
    run_cfg = checkpoint_config(ckpt_path, ckpt, data=data, grid=grid, data_updates=data_updates)
    dm = build_datamodule(run_cfg)
    if data is not None or data_updates:
        trained = trained_cameras(ckpt_path, ckpt)
        if trained is not None and tuple(dm.cameras) != trained:
            missing = [c for c in trained if c not in dm.cameras]
            raise ValueError(
                f"data.cameras: the split has cameras {list(dm.cameras)} but the model was trained on "
                f"{list(trained)}" + (f" (missing {missing})" if missing else " (other cameras or order)")
                + "; the attention study needs the training cameras, in their order"
            )
    if weights == "initial":
        from lara.training.fit import build

        # checkpoint_config dropped the pretraining (the checkpoint holds the trained encoder): step 0 needs it
        run_cfg.encoder_pretraining = ckpt["lara_config"].get("encoder_pretraining")
        _, module = build(run_cfg, dict(ckpt.get("lara_choices") or {}))
    else:
        module = build_module(run_cfg, dm)
        load_weights(module, ckpt, ckpt_path)
    if not isinstance(module.model, LaRa):
        raise ValueError(f"ckpt_path: {ckpt_path} holds a {type(module.model).__name__}, not a LaRa model")
    return ckpt_path, run_cfg, dict(ckpt.get("lara_choices") or {}), dm, module.model.eval()


def save_figure(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def sample_plots(out_dir: Path, attention: torch.Tensor, images: torch.Tensor, col_az: np.ndarray,
                 cameras, feat_hw, latent: int, head: int) -> dict[str, Path]:
    """The four PNGs of one sample. attention [H, N, C*h*w], images [C, 3, H, W], col_az [C, w]."""
    from matplotlib.image import imsave

    out_dir.mkdir(parents=True, exist_ok=True)
    c = len(cameras)
    raw = directional_intensity(attention, c, feat_hw)  # [H, N, C, w]
    heads, latents = raw.shape[:2]
    files = {}
    overlay = attention_overlay(attention[head, latent], images, cameras, feat_hw)
    scale = max(1, -(-960 // overlay.shape[1]))  # small CPU images: enlarge to about 960 px wide
    overlay = overlay.repeat(scale, axis=0).repeat(scale, axis=1)
    files["reprojection"] = out_dir / "reprojection.png"
    imsave(files["reprojection"], overlay)
    panels = [
        (f"latent {latent}, head {head}", peak_normalised(raw[head, latent])),
        (f"latent {latent}, mean of {heads} heads", peak_normalised(raw[:, latent].mean(0))),
        (f"mean of {latents} latents, head {head}", peak_normalised(raw[head].mean(0))),
    ]
    files["polar"] = save_figure(polar_figure(panels, col_az, cameras, ncols=3, panel_size=3.0), out_dir / "polar.png")
    per_head = [(f"head {i}", peak_normalised(raw[i].mean(0))) for i in range(heads)]
    files["polar_heads"] = save_figure(
        polar_figure(per_head, col_az, cameras, title="each head, averaged over latents"), out_dir / "polar_heads.png"
    )
    per_latent = [(f"latent {j}", peak_normalised(raw[:, j].mean(0))) for j in range(latents)]
    ncols = int(np.ceil(np.sqrt(latents)))
    files["polar_latents"] = save_figure(
        polar_figure(per_latent, col_az, cameras, ncols=ncols, panel_size=1.6, title="each latent, averaged over heads"),
        out_dir / "polar_latents.png",
    )
    return files


def attention_study(
    ckpt_path,
    out_dir,
    *,
    split: str = "val",
    num_samples: int | None = None,
    num_plot_samples: int = 2,
    latent: int = 0,
    head: int = 0,
    bin_deg: float = 1.0,
    batch_size: int | None = None,
    device: str = "cpu",
    data=None,
    grid=None,
    data_updates=None,
    progress: bool = True,
    weights: str = "trained",
) -> dict:
    """Run the study of one checkpoint (weights="initial": of its run at step 0, load_attention_model);
    returns (and writes as attention.json) its record."""
    from tqdm.auto import tqdm

    if split not in ("train", "val", "test"):
        raise ValueError(f"split must be train, val or test, got {split!r}")
    if num_samples is not None and num_samples < 1:
        raise ValueError(f"num_samples must be >= 1 or null (the whole split), got {num_samples}")
    start = time.time()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path, run_cfg, choices, dm, model = load_attention_model(ckpt_path, data=data, grid=grid,
                                                                  data_updates=data_updates, weights=weights)
    check_index("latent", latent, model.latents.shape[0], "latents.N")
    check_index("head", head, model.encoder_block.attn.heads, "latents.cross_heads")
    model.to(device)

    dataset = dm.dataset(split)
    n = len(dataset) if num_samples is None else min(int(num_samples), len(dataset))
    if n == 0:
        raise ValueError(f"split={split!r} has no samples")
    loader = DataLoader(Subset(dataset, range(n)), batch_size=batch_size or dm.val_batch_size,
                        shuffle=False, num_workers=dm.num_workers)
    cameras = list(dm.cameras)
    stride, offset = model.encoder.stride, model.encoder.pixel_offset
    pair_sums, pair_names, seen, plots = None, None, 0, []
    with torch.no_grad():
        for batch in tqdm(loader, desc=f"attention on {split}", disable=not progress):
            images = batch["images"].to(device)
            intrinsics, cam_to_ego = batch["intrinsics"].to(device), batch["cam_to_ego"].to(device)
            _, attention = model(images, intrinsics, cam_to_ego, return_attention=True)
            att, feat_hw = attention["input"], attention["feat_hw"]  # [B, H, N, C*h*w]
            for i in range(att.shape[0]):
                # Calibration differs per sample (jitter, other cars): its own azimuths and bins.
                col_az = column_azimuths(batch["intrinsics"][i], batch["cam_to_ego"][i], feat_hw, stride, offset)
                bins = azimuth_bins(col_az, bin_deg)
                pairs = neighbour_pairs(bins)
                names = [f"{cameras[a]}|{cameras[b]}" for a, b in pairs]
                if pair_names is None:
                    pair_names, pair_sums = names, np.zeros(len(names))
                elif names != pair_names:
                    raise ValueError(f"sample {seen}: neighbouring cameras {names} differ from the first sample's {pair_names}")
                intensity = peak_normalised(directional_intensity(att[i], len(cameras), feat_hw))  # [H, N, C, w]
                if pairs:
                    pair_sums += overlap_mse(intensity, bins, pairs).mean(axis=(0, 1))  # mean over heads, latents
                if seen < num_plot_samples:
                    files = sample_plots(out_dir / f"sample{seen}", att[i].cpu(), batch["images"][i], col_az,
                                         cameras, feat_hw, latent, head)
                    plots.append({"token": batch["token"][i], **{k: str(v) for k, v in files.items()}})
                seen += 1

    per_pair = dict(zip(pair_names, (pair_sums / seen).tolist()))
    mse = float(np.mean(list(per_pair.values()))) if per_pair else None
    if mse is None:
        log.warning("no two cameras of this rig see a common azimuth: the MSE on overlaps is undefined")
    record = {
        "checkpoint": str(ckpt_path),
        "weights": weights,
        "input_emb": input_embedding_name(run_cfg, choices),  # e.g. rays, cam_idx_fourier
        "split": split,
        "num_samples": seen,
        "cameras": cameras,
        "mse_on_overlaps": mse,
        "mse_on_overlaps_per_pair": per_pair,
        "averaged_over": "camera pairs, latents, heads and samples",
        "normalisation": "each (sample, head, latent) intensity divided by its peak over cameras and columns",
        "bin_deg": bin_deg,
        "latent": latent,
        "head": head,
        "num_latents": int(model.latents.shape[0]),
        "num_heads": int(model.encoder_block.attn.heads),
        "feat_hw": list(feat_hw),
        "paper_mse_on_overlaps_nuscenes": PAPER_MSE_ON_OVERLAPS,
        "plots": plots,
        "wall_time_s": time.time() - start,
        "output_dir": str(out_dir.resolve()),
    }
    (out_dir / "attention.json").write_text(json.dumps(record, indent=2))
    return record


def attention_over_sweep(
    sweep_dir,
    *,
    checkpoint: str = "best",
    out_dir=None,
    split: str = "val",
    num_samples: int | None = None,
    bin_deg: float = 1.0,
    data=None,
    grid=None,
    data_updates=None,
    progress: bool = True,
    untrained: bool = True,
    learnt_floor: float = 5.0,
    **plot_kwargs,
) -> dict:
    """The study of every finished run of a sweep, and one table of the MSE on overlaps.

    With `untrained`, each run's model at step 0 (weights="initial") is studied too, into
    `<out>/<run>/untrained/`: what the metric reads before any learning. The table compares each
    row with that and with the camera-blind row, paired by seed, over the runs whose best val IoU
    reaches `learnt_floor` (percent; lara.evaluation.attention_metrics.overlap_table).
    Each run's study (its attention.json and PNGs) goes to `<out>/<run dir relative to the sweep>/`;
    `<out>` (default `<sweep_dir>/attention`) gets results.json (one entry per run, written after
    each study, so an interrupted command resumes) and attention.md (mean ± std over seeds per
    sweep setting, beside the paper's). A run whose study fails is recorded with its error and the
    others go on. The other arguments are attention_study's; `plot_kwargs` (latent, head,
    num_plot_samples, batch_size, device) change what is drawn or how fast, not the MSE.
    """
    from tqdm.auto import tqdm

    from lara.evaluation.attention_metrics import overlap_table
    from lara.analysis.runs import load_runs, run_checkpoint
    from lara.atomic import write_json

    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "attention"
    runs = [r for r in load_runs(sweep_dir) if r.status == "ok"]
    if not runs:
        raise ValueError(f"sweep_dir: {sweep_dir} has no finished (status ok) runs to study")
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    # What the MSE depends on: a run studied with other settings is studied again.
    settings = dict(split=split, num_samples=num_samples, bin_deg=float(bin_deg), data=data, grid=grid,
                    data_updates=data_updates or {}, untrained=bool(untrained))
    settings = json.loads(json.dumps(settings, default=str))  # DictConfigs as plain values
    for run in tqdm(runs, desc="attention study", unit="run", disable=not progress):
        key = str(run.path.relative_to(sweep_dir))
        ckpt = str(run_checkpoint(run, checkpoint))
        entry = {"run": str(run.path.resolve()), "overrides": run.overrides, "seed": run.record.seed, "checkpoint": ckpt,
                 "settings": settings}
        done = results.get(key)
        if done and done["status"] == "ok" and all(done.get(k) == v for k, v in entry.items()):
            continue  # studied already, same checkpoint and settings
        try:
            common = dict(progress=False, split=split, num_samples=num_samples, bin_deg=bin_deg, data=data, grid=grid,
                          data_updates=data_updates)
            record = attention_study(ckpt, out / key, **common, **plot_kwargs)
            best = run.record.metric("best.val/iou")
            entry.update(status="ok", mse_on_overlaps=record["mse_on_overlaps"], input_emb=record["input_emb"],
                         num_samples=record["num_samples"], wall_time_s=record["wall_time_s"],
                         best_val_iou=None if best is None else 100.0 * best)
            if untrained:
                initial = attention_study(ckpt, out / key / "untrained", weights="initial", **common,
                                          **{**plot_kwargs, "num_plot_samples": 0})
                entry.update(untrained_mse_on_overlaps=initial["mse_on_overlaps"],
                             wall_time_s=entry["wall_time_s"] + initial["wall_time_s"])
        except Exception as err:  # recorded; the other runs go on
            entry.update(status="failed", reason=f"{type(err).__name__}: {err}")
            log.error("attention study of %s failed: %s", key, entry["reason"])
        results[key] = entry
        write_json(results_path, results)
    current = {str(r.path.relative_to(sweep_dir)) for r in runs}
    results = {k: v for k, v in results.items() if k in current}
    markdown = out / "attention.md"
    markdown.write_text(overlap_table(results, title=sweep_dir.name, split=split, learnt_floor=learnt_floor))
    return {"results": results, "markdown": markdown}

