"""The paper's attention study (section 4.4; supplementary, "attention consistency across cameras").

Pure functions (numpy / torch / matplotlib) on LaRa's input-to-latent attention, as
`LaRa.forward(..., return_attention=True)` gives it: `attention["input"]` [B, H, N, C*h*w]
(heads, latents, tokens camera-major then row-major) and `attention["feat_hw"]` = (h, w).

- Directional intensity: the attention averaged over each column's rows, one value per camera
  and feature column, placed at the azimuth of the column's ray (ego frame, radians: 0 forward,
  positive to the left, as atan2(y, x)).
- Polar plots of it, cameras coloured, front up and left on the left (matplotlib figures).
- The MSE on overlaps: each pair of neighbouring cameras (cameras whose fields of view share
  azimuths) compared on the azimuths both see, after interpolating each camera's columns onto
  common azimuth bins. 0 means the attention agrees across cameras wherever they overlap.
- The attention of one latent and one head reprojected onto the camera images.

Normalisation (ours; the paper does not state one): an intensity is divided by its peak over
all cameras and columns, so it lies in [0, 1] whatever the number of tokens, and the MSE on
overlaps lies in [0, 1]. Averages over heads or latents are taken before normalising.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from lara.data.batch import denormalise_image
from lara.geometry import ray_directions
from lara.model.azimuth_prior import horizontal_unit
from lara.visualise import camera_mosaic

# Camera colours of the paper's figures (supplementary, "attention consistency").
CAMERA_COLOURS = {
    "CAM_FRONT": "#0053D6",
    "CAM_FRONT_LEFT": "#D60000",
    "CAM_FRONT_RIGHT": "#666666",
    "CAM_BACK": "#D6D200",
    "CAM_BACK_LEFT": "#04D600",
    "CAM_BACK_RIGHT": "#00D6CF",
}


def wrap_angle(a):
    """Angles (radians) wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------------- intensity


def column_azimuths(intrinsics, cam_to_ego, feat_hw: tuple[int, int], stride: int, offset: float = 0.0) -> np.ndarray:
    """Azimuth (radians, ego frame) of each feature column's ray: [C, 3, 3], [C, 4, 4] -> [C, w].

    Cell u sees pixel stride * u + offset (the encoder's pixel_offset), as in the model's rays.
    The rays of one column differ a little from row to row when a camera is pitched or rolled;
    the column's azimuth is that of their mean horizontal direction.
    """
    h, w = feat_hw
    k = torch.as_tensor(np.asarray(intrinsics), dtype=torch.float64)[None]
    e = torch.as_tensor(np.asarray(cam_to_ego), dtype=torch.float64)[None]
    dirs = ray_directions(k, e, h, w, stride, offset)[0]  # [C, h, w, 3]
    mean = horizontal_unit(dirs).mean(dim=1)  # [C, w, 2]
    return torch.atan2(mean[..., 1], mean[..., 0]).numpy()


def directional_intensity(attention, num_cameras: int, feat_hw: tuple[int, int]) -> np.ndarray:
    """Attention averaged over image rows: [..., C*h*w] -> [..., C, w] (not normalised)."""
    h, w = feat_hw
    a = attention.detach().float().cpu().numpy() if torch.is_tensor(attention) else np.asarray(attention, np.float64)
    if a.shape[-1] != num_cameras * h * w:
        raise ValueError(
            f"attention has {a.shape[-1]} tokens, expected C * h * w = {num_cameras} * {h} * {w} = {num_cameras * h * w}"
        )
    return a.reshape(*a.shape[:-1], num_cameras, h, w).mean(axis=-2)


def peak_normalised(intensity: np.ndarray) -> np.ndarray:
    """Each [C, w] intensity divided by its peak over cameras and columns: [..., C, w] -> same, in [0, 1]."""
    x = np.asarray(intensity, dtype=np.float64)
    peak = x.max(axis=(-2, -1), keepdims=True)
    return x / np.maximum(peak, np.finfo(np.float64).tiny)


# ----------------------------------------------------------------------------- overlaps


@dataclass(frozen=True)
class AzimuthBins:
    """Common azimuth bins and how each camera's columns interpolate onto them.

    centres [K] radians in [-pi, pi); weights [C, K, w]: a bin's value is a linear
    interpolation of the camera's two nearest column centres (extended linearly over the
    outer half columns, up to the image edges); covered [C, K]: the bins the camera sees.
    """

    centres: np.ndarray
    weights: np.ndarray
    covered: np.ndarray

    def resample(self, intensity: np.ndarray) -> np.ndarray:
        """[..., C, w] -> [..., C, K] (0 on bins a camera does not see)."""
        return np.einsum("...cw,ckw->...ck", intensity, self.weights)


def camera_span(col_az: np.ndarray) -> tuple[float, np.ndarray]:
    """(centre azimuth, column azimuths relative to it) of one camera's columns [w]."""
    centre = math.atan2(np.sin(col_az).mean(), np.cos(col_az).mean())
    return centre, wrap_angle(col_az - centre)


def azimuth_bins(col_az: np.ndarray, bin_deg: float = 1.0) -> AzimuthBins:
    """Bins of `bin_deg` degrees around the car, and each camera's interpolation onto them.

    col_az [C, w] from column_azimuths. A camera's field of view runs from its first column
    centre to its last one, extended by half a column at each end (a feature cell covers its
    pixels up to the image edge).
    """
    if not 0.0 < bin_deg <= 90.0:
        raise ValueError(f"bin_deg must be in (0, 90] degrees, got {bin_deg}")
    col_az = np.asarray(col_az, dtype=np.float64)
    c, w = col_az.shape
    if w < 2:
        raise ValueError(f"the overlap MSE needs at least 2 feature columns per camera, got w={w}")
    k = int(round(360.0 / bin_deg))
    centres = -math.pi + (np.arange(k) + 0.5) * (2.0 * math.pi / k)
    weights = np.zeros((c, k, w))
    covered = np.zeros((c, k), dtype=bool)
    for cam in range(c):
        centre, rel = camera_span(col_az[cam])
        order = np.argsort(rel)
        x = rel[order]  # ascending azimuths of the columns (the image's columns run right to left)
        if np.any(np.diff(x) <= 0):
            raise ValueError(f"camera {cam}: its columns' azimuths are not distinct (degenerate calibration)")
        lo, hi = x[0] - (x[1] - x[0]) / 2.0, x[-1] + (x[-1] - x[-2]) / 2.0
        r = wrap_angle(centres - centre)  # [K]
        seen = (r >= lo) & (r <= hi)
        j = np.clip(np.searchsorted(x, r) - 1, 0, w - 2)
        t = (r - x[j]) / (x[j + 1] - x[j])
        bins = np.nonzero(seen)[0]
        weights[cam, bins, order[j[bins]]] += 1.0 - t[bins]
        weights[cam, bins, order[j[bins] + 1]] += t[bins]
        covered[cam] = seen
    return AzimuthBins(centres=centres, weights=weights, covered=covered)


def neighbour_pairs(bins: AzimuthBins) -> list[tuple[int, int]]:
    """Camera pairs (a < b) that see at least one common azimuth bin."""
    c = bins.covered.shape[0]
    return [(a, b) for a in range(c) for b in range(a + 1, c) if np.any(bins.covered[a] & bins.covered[b])]


def overlap_mse(intensity: np.ndarray, bins: AzimuthBins, pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """MSE between the two cameras of each pair on the bins both see: [..., C, w] -> [..., P].

    `intensity` is normalised by the caller (peak_normalised): the metric compares levels.
    """
    if not pairs:
        raise ValueError("no two cameras see a common azimuth: the MSE on overlaps is undefined for this rig")
    resampled = bins.resample(np.asarray(intensity, dtype=np.float64))  # [..., C, K]
    out = []
    for a, b in pairs:
        common = bins.covered[a] & bins.covered[b]  # [K]
        diff = resampled[..., a, common] - resampled[..., b, common]
        out.append((diff**2).mean(axis=-1))
    return np.stack(out, axis=-1)


# ----------------------------------------------------------------------------- plots


def camera_colour(name: str, index: int) -> str:
    if name in CAMERA_COLOURS:
        return CAMERA_COLOURS[name]
    from matplotlib import colormaps

    r, g, b, _ = colormaps["tab10"](index % 10)
    return f"#{int(r * 255):02x}{int(g * 255):02x}{int(b * 255):02x}"


def draw_polar(ax, intensity: np.ndarray, col_az: np.ndarray, cameras: Sequence[str], title: str | None = None) -> None:
    """One polar plot of a normalised intensity [C, w] at column azimuths [C, w], cameras coloured.

    Front up, left on the left (azimuth counter-clockwise from up); radius = intensity in [0, 1].
    """
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(1)
    for cam, name in enumerate(cameras):
        centre, rel = camera_span(col_az[cam])
        order = np.argsort(rel)
        theta = centre + rel[order]  # unwrapped, so a camera across the +-180 deg line stays one curve
        r = intensity[cam][order]
        colour = camera_colour(name, cam)
        ax.plot(theta, r, color=colour, linewidth=1.2, label=name)
        ax.fill_between(theta, 0.0, r, color=colour, alpha=0.25, linewidth=0)
    ax.set_ylim(0.0, 1.05)
    ax.set_yticklabels([])
    ax.set_xticks(np.radians([0, 90, 180, 270]))
    ax.set_xticklabels(["front", "left", "back", "right"], fontsize=6)
    ax.tick_params(pad=-2)
    if title:
        ax.set_title(title, fontsize=8, pad=4)


def polar_figure(panels: Sequence[tuple[str, np.ndarray]], col_az: np.ndarray, cameras: Sequence[str],
                 ncols: int | None = None, panel_size: float = 2.2, title: str | None = None):
    """A grid of polar plots, one per (title, normalised intensity [C, w]); a matplotlib Figure.

    Built without pyplot, so it neither needs nor changes a backend (scripts save it, notebooks
    display it).
    """
    from matplotlib.figure import Figure

    n = len(panels)
    if n == 0:
        raise ValueError("polar_figure: no panels to draw")
    ncols = ncols or min(n, 8)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(panel_size * ncols, panel_size * nrows + 0.5))
    axes = fig.subplots(nrows, ncols, subplot_kw={"projection": "polar"}, squeeze=False)
    for ax, (name, intensity) in zip(axes.flat, panels):
        draw_polar(ax, intensity, col_az, cameras, name)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    legend_cols = max(1, min(len(labels), int(panel_size * ncols / 1.8)))  # about 1.8 inch per entry
    fig.legend(handles, labels, loc="lower center", ncol=legend_cols, fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    legend_rows = math.ceil(len(labels) / legend_cols)
    fig.tight_layout(rect=(0, 0.04 * legend_rows + 0.02, 1, 0.97 if title else 1))
    return fig


def attention_overlay(attention, images, cameras: Sequence[str], feat_hw: tuple[int, int],
                      alpha: float = 0.55, colormap: str = "jet") -> np.ndarray:
    """One latent and head's attention [C*h*w] over the images [C, 3, H, W] (ImageNet-normalised).

    The attention is normalised by its peak over all cameras (relative levels across cameras
    stay visible), upsampled bilinearly to each image and blended onto it; the cameras are tiled
    as the rig is laid out (lara.visualise.camera_mosaic). Returns RGB uint8.
    """
    import cv2
    from matplotlib import colormaps

    images = images.detach().cpu().numpy() if torch.is_tensor(images) else np.asarray(images)
    c, _, height, width = images.shape
    h, w = feat_hw
    a = attention.detach().float().cpu().numpy() if torch.is_tensor(attention) else np.asarray(attention, np.float32)
    if a.shape != (c * h * w,):
        raise ValueError(f"attention must be [C*h*w] = [{c * h * w}] for {c} cameras of {h} x {w} tokens, got {list(a.shape)}")
    a = a.reshape(c, h, w) / max(float(a.max()), np.finfo(np.float32).tiny)
    cmap = colormaps[colormap]
    tiles = []
    for cam in range(c):
        heat = cv2.resize(a[cam].astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
        heat_rgb = cmap(np.clip(heat, 0.0, 1.0))[..., :3] * 255.0
        rgb = denormalise_image(images[cam]).astype(np.float32)
        tiles.append(((1.0 - alpha) * rgb + alpha * heat_rgb).astype(np.uint8))
    return camera_mosaic(tiles, list(cameras))


# ----------------------------------------------------------------------------- sweep table


# Input embeddings that carry no camera geometry: pixel position only (the camera-blind baseline).
CAMERA_BLIND = ("fourier",)


def _paired_test(a: dict, b: dict):
    """The paired t-test of a[seed] - b[seed] over the seeds both have (None with fewer than 2), and those seeds."""
    from lara.analysis.stats import paired_t

    seeds = sorted(set(a) & set(b))
    return (paired_t([a[s] - b[s] for s in seeds]) if len(seeds) >= 2 else None), seeds


def _paired(a: dict, b: dict) -> str:
    """'mean [low, high], p = ..., n seeds' of a[seed] - b[seed] over the seeds both have (needs 2)."""
    test, seeds = _paired_test(a, b)
    if test is None:
        return f"— ({len(seeds)} seed{'s' if len(seeds) != 1 else ''} in common)"
    low, high = test.interval(0.95)
    return f"{test.mean:+.4f} [{low:+.4f}, {high:+.4f}], p = {test.p:.2g}, {len(seeds)} seeds"


def _ranked(a: dict, b: dict) -> tuple[str, str]:
    """(verdict, reason) of the claim that a's MSE is below b's, paired by seed, at lara.analysis.findings.ALPHA."""
    from lara.analysis.findings import ALPHA, REPRODUCED, REVERSED, UNDECIDED

    test, seeds = _paired_test(a, b)
    if test is None:
        return UNDECIDED, f"{len(seeds)} seed(s) in common, a paired test needs 2"
    if test.p >= ALPHA:
        return UNDECIDED, f"p = {test.p:.2g}"
    return (REPRODUCED if test.mean < 0 else REVERSED), f"p = {test.p:.2g}"


def overlap_table(results: dict, title: str, split: str = "val", learnt_floor: float = 5.0) -> str:
    """Markdown: the MSE on overlaps per sweep setting (mean ± std over seeds), beside the paper's,
    and what it means: each row against its own architecture untrained and against the camera-blind
    row, paired by seed over the runs that learnt (best val IoU >= learnt_floor %).

    `results`: {run key: entry} of lara.evaluation.attention_study.attention_over_sweep, each entry
    with overrides, seed, status and (when ok) mse_on_overlaps, input_emb, best_val_iou and
    untrained_mse_on_overlaps (the last two absent from older entries: shown as —).
    """
    from pathlib import Path

    from lara.analysis.paper import PAPER_MSE_ON_OVERLAPS as PAPER
    from lara.analysis.runs import Run, mean_std, setting_label, setting_sort_key, swept_keys

    keys = swept_keys([Run(Path(e["run"]), "ok", e["overrides"]) for e in results.values()])
    rows: dict = {}
    for entry in results.values():
        setting = tuple((k, entry["overrides"].get(k, "")) for k in keys)
        rows.setdefault(setting, []).append(entry)

    def cell(values):
        mean, std = mean_std(values)
        return "—" if not values else f"{mean:.4f}" + ("" if len(values) == 1 else f" ± {std:.4f}")

    head = " / ".join(keys) or "setting"
    lines = [
        f"## MSE on overlaps: {title}",
        "",
        f"Input-to-latent attention consistency across neighbouring cameras on the {split} split "
        "(`python src/attention.py sweep_dir=...`): mean ± std over seeds of each run's best checkpoint; "
        "lower means the attention agrees where cameras overlap. Paper: nuScenes, its own normalisation. "
        "Untrained: the same run's model at step 0 (its seed, its config, its pretrained encoder if any).",
        "",
        f"| {head} | MSE on overlaps | per seed | untrained (step 0) | best val IoU (%) | paper |",
        "| --- | ---: | --- | ---: | --- | ---: |",
    ]
    failed, trained, untrained, learnt, emb_of = [], {}, {}, {}, {}
    for setting in sorted(rows, key=setting_sort_key):
        entries = sorted(rows[setting], key=lambda e: e["seed"])
        ok = [e for e in entries if e["status"] == "ok" and e["mse_on_overlaps"] is not None]
        failed += [(setting, e) for e in entries if e["status"] != "ok"]
        emb_of[setting] = ok[0]["input_emb"] if ok else dict(setting).get("input_emb")
        trained[setting] = {e["seed"]: e["mse_on_overlaps"] for e in ok}
        untrained[setting] = {e["seed"]: e["untrained_mse_on_overlaps"] for e in ok
                              if e.get("untrained_mse_on_overlaps") is not None}
        learnt[setting] = {e["seed"] for e in ok if (e.get("best_val_iou") or 0.0) >= learnt_floor}
        seeds = ", ".join(f"{e['seed']}: {e['mse_on_overlaps']:.4f}" for e in ok) or "—"
        ious = ", ".join(f"{e['best_val_iou']:.1f}" for e in ok if e.get("best_val_iou") is not None) or "—"
        emb = emb_of[setting]
        paper = f"{PAPER[emb]:.4f}" if emb in PAPER else "—"
        lines.append(f"| {setting_label(setting)} | {cell(list(trained[setting].values()))} | {seeds} | "
                     f"{cell(list(untrained[setting].values()))} | {ious} | {paper} |")

    blind = [s for s in rows if emb_of[s] in CAMERA_BLIND]
    lines += [
        "",
        f"Paired by seed (differences of MSE; 95 % CI, Student t), over the runs that learnt: best val IoU "
        f"≥ {learnt_floor:g} %. A model that learnt nothing is not evidence of consistency; the camera-blind "
        f"row ({', '.join(CAMERA_BLIND)}: pixel position only, it cannot tell the cameras apart) is taken "
        "whatever its IoU, as the level of a model that cannot use the rig.",
        "",
        f"| {head} | runs that learnt | trained − untrained | − camera-blind |",
        "| --- | ---: | --- | --- |",
    ]
    for setting in sorted(rows, key=setting_sort_key):
        kept = learnt[setting] if emb_of[setting] not in CAMERA_BLIND else set(trained[setting])
        mine = {s: v for s, v in trained[setting].items() if s in kept}
        vs_initial = _paired(mine, untrained[setting]) if untrained[setting] else "— (no untrained study)"
        other = [b for b in blind if all(v == dict(b).get(k) for k, v in setting if k != "input_emb")]
        if emb_of[setting] in CAMERA_BLIND:
            vs_blind = "(the camera-blind row)"
        elif not other:
            vs_blind = "— (no camera-blind row in this sweep)"
        else:
            vs_blind = _paired(mine, trained[other[0]])
        lines.append(f"| {setting_label(setting)} | {len(kept)} of {len(trained[setting])} | {vs_initial} | {vs_blind} |")

    # The paper's claim (supplementary): rays far more consistent across cameras than camera index + Fourier.
    by_emb = {emb_of[s]: s for s in rows if len(keys) == 1 and keys[0] == "input_emb"}
    if "rays" in by_emb and "cam_idx_fourier" in by_emb:
        r, c = by_emb["rays"], by_emb["cam_idx_fourier"]
        both = learnt[r] & learnt[c]
        a = {s: v for s, v in trained[r].items() if s in both}
        b = {s: v for s, v in trained[c].items() if s in both}
        per_seed = ", ".join(f"{s}: {a[s] - b[s]:+.4f}" for s in sorted(set(a) & set(b))) or "none"
        verdict, reason = _ranked(a, b)
        lines += ["", f"**rays below cam_idx_fourier** (paper: 0.0068 against 0.0896): rays − cam_idx_fourier "
                      f"per seed {per_seed}; {_paired(a, b)}: **{verdict}** ({reason})."]
    if failed:
        lines += ["", "Not studied:", ""]
        lines += [f"- {setting_label(s)}, seed {e['seed']}: {e.get('reason', e['status'])}" for s, e in failed]
    return "\n".join(lines) + "\n"
