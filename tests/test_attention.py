"""The attention study: directional intensity, MSE on overlaps, polar plots, the geometry-free
check, src/attention.py and notebooks/attention_study.ipynb on tiny checkpoints."""

from __future__ import annotations

import json
import math
import statistics
import os
import subprocess
import sys

import nbformat
import numpy as np
import pytest
import torch
from helpers import REPO, compose, run_cli
from helpers.calibration import outputs_with_right_and_wrong_calibration
from nbclient import NotebookClient

from lara.evaluation.attention_metrics import (
    azimuth_bins,
    column_azimuths,
    directional_intensity,
    draw_polar,
    neighbour_pairs,
    overlap_mse,
    overlap_table,
    peak_normalised,
    wrap_angle,
)
from lara.evaluation import attention_study as study_module
from lara.evaluation.attention_study import attention_over_sweep, attention_study
from lara.data.batch import NUSCENES_CAMERAS
from lara.data.simscenes.rig import rig_cameras, rig_specs
from lara.geometry import BevGrid, camera_rotation, ray_directions, rigid_transform
from lara.training.build import build_model

STRIDE = 8


def nuscenes_rig(image_hw=(56, 120)):
    intrinsics, cam_to_ego = rig_cameras(rig_specs("nuscenes"), image_hw)
    feat_hw = (math.ceil(image_hw[0] / STRIDE), math.ceil(image_hw[1] / STRIDE))
    return intrinsics, cam_to_ego, feat_hw


def token_azimuths(intrinsics, cam_to_ego, feat_hw):
    """Azimuth of every token's own ray: [C*h*w]."""
    d = ray_directions(torch.tensor(intrinsics)[None], torch.tensor(cam_to_ego)[None], *feat_hw, STRIDE)[0]
    return torch.atan2(d[..., 1], d[..., 0]).reshape(-1).numpy()


def direction_attention(azimuths, heads=3, latents=4, kappa=2.0):
    """A softmax attention [H, N, tokens] that depends on nothing but each token's ray azimuth."""
    homes = np.linspace(0.0, 2.0 * math.pi, heads * latents, endpoint=False).reshape(heads, latents, 1)
    a = np.exp(kappa * np.cos(azimuths - homes))
    return a / a.sum(-1, keepdims=True)


# ----------------------------------------------------------------------------- the metric


def test_neighbouring_cameras_of_the_nuscenes_rig_are_the_six_around_the_car():
    intrinsics, cam_to_ego, feat_hw = nuscenes_rig()
    bins = azimuth_bins(column_azimuths(intrinsics, cam_to_ego, feat_hw, STRIDE))
    pairs = {frozenset((NUSCENES_CAMERAS[a], NUSCENES_CAMERAS[b])) for a, b in neighbour_pairs(bins)}
    ring = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT"]
    assert pairs == {frozenset((ring[i], ring[(i + 1) % 6])) for i in range(6)}
    # REFERENCE.md: neighbouring views overlap by only 5-11 degrees (1-degree bins, +-2 at the ends).
    for a, b in neighbour_pairs(bins):
        assert 3 <= np.sum(bins.covered[a] & bins.covered[b]) <= 13


@pytest.mark.parametrize("image_hw", [(56, 120), (224, 480)])
def test_mse_on_overlaps_is_zero_for_an_attention_of_the_ray_direction_only(image_hw):
    intrinsics, cam_to_ego, feat_hw = nuscenes_rig(image_hw)
    attention = direction_attention(token_azimuths(intrinsics, cam_to_ego, feat_hw))
    bins = azimuth_bins(column_azimuths(intrinsics, cam_to_ego, feat_hw, STRIDE))
    intensity = peak_normalised(directional_intensity(attention, 6, feat_hw))
    mse = overlap_mse(intensity, bins, neighbour_pairs(bins))
    assert mse.shape == (3, 4, 6)  # heads, latents, pairs
    # Only the interpolation between column centres is left: far below the paper's rays (0.0068).
    assert mse.mean() < 1e-5


def test_mse_on_overlaps_is_positive_for_an_attention_that_depends_on_the_camera():
    intrinsics, cam_to_ego, feat_hw = nuscenes_rig()
    attention = direction_attention(token_azimuths(intrinsics, cam_to_ego, feat_hw))
    h, w = feat_hw
    per_camera = np.repeat(1.0 + 0.5 * np.arange(6), h * w)  # camera k weighs 1 + k / 2
    attention = attention * per_camera
    attention /= attention.sum(-1, keepdims=True)
    bins = azimuth_bins(column_azimuths(intrinsics, cam_to_ego, feat_hw, STRIDE))
    mse = overlap_mse(peak_normalised(directional_intensity(attention, 6, feat_hw)), bins, neighbour_pairs(bins))
    assert mse.mean(axis=(0, 1)).min() > 1e-3 and mse.mean() > 1e-2  # every pair, averaged over heads and latents


def test_a_rig_without_overlaps_has_no_mse():
    intrinsics, cam_to_ego, feat_hw = nuscenes_rig()
    keep = [NUSCENES_CAMERAS.index(c) for c in ("CAM_FRONT", "CAM_BACK")]
    bins = azimuth_bins(column_azimuths(intrinsics[keep], cam_to_ego[keep], feat_hw, STRIDE))
    assert neighbour_pairs(bins) == []
    with pytest.raises(ValueError, match="no two cameras see a common azimuth"):
        overlap_mse(np.ones((2, feat_hw[1])), bins, [])


# ----------------------------------------------------------------------------- polar projection


def test_an_attention_peaking_at_one_column_lands_at_that_columns_azimuth():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image_hw, feat_hw = (32, 64), (4, 8)
    fx, cx, cy = 40.0, 31.5, 15.5
    k = np.array([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]])
    yaws = (90.0, -150.0)  # left, and back-right across the +-180 degree line
    intrinsics = np.stack([k, k])
    cam_to_ego = np.stack([rigid_transform(camera_rotation(y), (0.0, 0.0, 1.5)) for y in yaws])
    cam, col = 1, 2
    attention = np.full((2, *feat_hw), 1e-3)
    attention[cam, :, col] = 1.0  # every row of one column
    attention = attention.reshape(-1) / attention.sum()

    # By hand: column col sees pixel 8 col (the encoder's pixel_offset 0); right of the principal point is clockwise.
    expected = wrap_angle(math.radians(yaws[cam]) - math.atan((STRIDE * col - cx) / fx))
    col_az = column_azimuths(intrinsics, cam_to_ego, feat_hw, STRIDE)
    assert col_az[cam, col] == pytest.approx(float(expected), abs=1e-9)
    intensity = peak_normalised(directional_intensity(attention, 2, feat_hw))
    assert np.unravel_index(intensity.argmax(), intensity.shape) == (cam, col)
    bins = azimuth_bins(col_az, bin_deg=1.0)
    peak_bin = bins.centres[bins.resample(intensity)[cam].argmax()]
    assert abs(wrap_angle(peak_bin - expected)) <= math.radians(0.5)
    # The polar plot draws the peak at that azimuth (front up, counter-clockwise = left).
    fig, ax = plt.subplots(subplot_kw={"projection": "polar"})
    draw_polar(ax, intensity, col_az, ["CAM_A", "CAM_B"])
    theta, r = ax.lines[cam].get_data()
    assert abs(wrap_angle(theta[np.argmax(r)] - expected)) < 1e-9 and r.max() == 1.0
    assert ax.get_theta_offset() == pytest.approx(math.pi / 2) and ax.get_theta_direction() == 1
    plt.close(fig)


# ----------------------------------------------------------------------------- geometry-free check


def tiny_model(*overrides):
    cfg = compose(["experiment=tiny", *overrides])
    model = build_model(cfg, num_cameras=6, grid=BevGrid.from_config(cfg.grid), num_outputs=1,
                        image_size=cfg.data.image_size)
    return model.eval()


@pytest.mark.parametrize(
    "overrides, geometry_free",
    [
        (["input_emb=fourier", "azimuth_bias.kappa=0"], True),
        (["input_emb=fourier", "trainability=sharp_attention"], True),
        (["input_emb=fourier", "azimuth_bias.kappa=16"], False),  # the bias carries ray azimuths
        (["input_emb=rays", "azimuth_bias.kappa=0"], False),  # the embedding does
    ],
    ids=["fourier_no_bias", "fourier_sharp_attention", "fourier_bias", "rays_no_bias"],
)
def test_only_the_embeddings_carry_calibration(overrides, geometry_free):
    torch.manual_seed(0)
    right, wrong = outputs_with_right_and_wrong_calibration(tiny_model(*overrides), (32, 64))
    if geometry_free:
        assert torch.equal(right, wrong)
    else:
        assert (right - wrong).abs().max() > 1e-4


# ----------------------------------------------------------------------------- entry point


def train_tiny(out_dir, input_emb):
    """A tiny checkpoint written by the training code itself (lara.training.run.train)."""
    from lara.training.run import train

    cfg = compose(["experiment=tiny", f"input_emb={input_emb}", "run_test=false", "trainer.max_steps=2",
                   "data.num_train=4", "data.num_val=2"])
    out_dir.mkdir(parents=True)
    cwd = os.getcwd()
    os.chdir(out_dir)  # outside Hydra, the run writes into the working directory
    try:
        assert train(cfg).status == "ok"
    finally:
        os.chdir(cwd)
    return out_dir / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="module")
def tiny_checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("attention_ckpts")
    return {emb: train_tiny(root / emb, emb) for emb in ("rays", "cam_idx_fourier")}


def test_cli_writes_the_json_and_the_plots(tiny_checkpoints, tmp_path):
    out = tmp_path / "study"
    proc = subprocess.run(
        [sys.executable, str(REPO / "src" / "attention.py"), f"ckpt_path={tiny_checkpoints['rays']}",
         "num_plot_samples=1", "latent=7", f"hydra.run.dir={out}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "MSE on overlaps (rays, 2 val samples)" in proc.stdout
    record = json.loads((out / "attention.json").read_text())
    assert record["input_emb"] == "rays" and record["num_samples"] == 2 and record["latent"] == 7
    assert len(record["mse_on_overlaps_per_pair"]) == 6  # the six neighbouring pairs of the rig
    assert 0.0 <= record["mse_on_overlaps"] <= 1.0
    assert record["mse_on_overlaps"] == pytest.approx(np.mean(list(record["mse_on_overlaps_per_pair"].values())))
    assert record["paper_mse_on_overlaps_nuscenes"] == {"cam_idx_fourier": 0.0896, "rays": 0.0068}
    names = {p.name for p in (out / "sample0").iterdir()}
    assert names == {"reprojection.png", "polar.png", "polar_heads.png", "polar_latents.png"}
    assert not (out / "sample1").exists()


def test_the_study_matches_the_metric_on_the_model_attention(tiny_checkpoints, tmp_path):
    """attention.json's number is the metric of lara.evaluation.attention_metrics on the model's own attention."""
    from lara.evaluation.attention_study import load_attention_model

    record = attention_study(tiny_checkpoints["cam_idx_fourier"], tmp_path, num_samples=1, num_plot_samples=0,
                             progress=False)
    _, _, _, dm, model = load_attention_model(tiny_checkpoints["cam_idx_fourier"])
    sample = dm.dataset("val")[0]
    with torch.no_grad():
        _, att = model(sample["images"][None], sample["intrinsics"][None], sample["cam_to_ego"][None],
                       return_attention=True)
    col_az = column_azimuths(sample["intrinsics"], sample["cam_to_ego"], att["feat_hw"], STRIDE)
    bins = azimuth_bins(col_az)
    intensity = peak_normalised(directional_intensity(att["input"][0], 6, att["feat_hw"]))
    expected = overlap_mse(intensity, bins, neighbour_pairs(bins)).mean()
    assert record["mse_on_overlaps"] == pytest.approx(float(expected), rel=1e-6)
    assert record["input_emb"] == "cam_idx_fourier" and record["plots"] == []


def test_the_untrained_study_reads_the_runs_own_step_0_model(tiny_checkpoints, tmp_path):
    """weights="initial": the config stored in the checkpoint, seeded and built as src/train.py builds it."""
    from lara.evaluation.attention_study import load_attention_model
    from lara.training.fit import build

    ckpt = tiny_checkpoints["rays"]
    trained = load_attention_model(ckpt)[-1].state_dict()
    initial = load_attention_model(ckpt, weights="initial")[-1].state_dict()
    # train_tiny's own config, built afresh: the same weights, tensor for tensor
    _, fresh = build(compose(["experiment=tiny", "input_emb=rays", "run_test=false", "trainer.max_steps=2",
                              "data.num_train=4", "data.num_val=2"]), {})
    assert fresh.model.state_dict().keys() == initial.keys()
    for key, value in fresh.model.state_dict().items():
        assert torch.equal(initial[key], value), key
    assert not torch.equal(initial["latents"], trained["latents"])  # two steps of training moved them
    record = attention_study(ckpt, tmp_path / "initial", weights="initial", num_samples=1, num_plot_samples=0,
                             progress=False)
    after = attention_study(ckpt, tmp_path / "trained", num_samples=1, num_plot_samples=0, progress=False)
    assert (record["weights"], after["weights"]) == ("initial", "trained")
    assert record["mse_on_overlaps"] != after["mse_on_overlaps"]
    with pytest.raises(ValueError, match=r"weights must be one of \['trained', 'initial'\], got 'step0'"):
        attention_study(ckpt, tmp_path / "bad", weights="step0")


# ----------------------------------------------------------------------------- bad input


def test_bad_checkpoints_are_named(tmp_path):
    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="ckpt_path: .*notes.ckpt is not a readable checkpoint"):
        attention_study(text, tmp_path / "a")
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {"model.fc.weight": torch.zeros(2, 2)}, "lara_config": {"seed": 0}}, other)
    with pytest.raises(ValueError, match="ckpt_path: .*other.ckpt has no LaRa input cross-attention"):
        attention_study(other, tmp_path / "b")
    with pytest.raises(ValueError, match="ckpt_path: no checkpoint file"):  # ConfigError: one line from the CLI
        attention_study(tmp_path / "missing.ckpt", tmp_path / "c")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"latent": 8}, r"latent=8 is out of range: the model has latents.N=8 \(valid latent: 0..7\)"),
        ({"head": 1}, r"head=1 is out of range: the model has latents.cross_heads=1 \(valid head: 0..0\)"),
        ({"head": -1}, r"head=-1 is out of range"),
        ({"split": "validation"}, "split must be train, val or test, got 'validation'"),
        ({"data_updates": {"cameras": ["CAM_FRONT", "CAM_BACK"]}},
         r"data.cameras: the split has cameras \['CAM_FRONT', 'CAM_BACK'\] but the model was trained on .*"
         r"missing \['CAM_FRONT_LEFT', 'CAM_FRONT_RIGHT', 'CAM_BACK_LEFT', 'CAM_BACK_RIGHT'\]"),
        ({"data_updates": {"rig": "five_camera"}}, r"data.cameras: .* \(missing \['CAM_BACK'\]\)"),
    ],
    ids=["latent", "head", "negative_head", "split", "cameras", "rig"],
)
def test_bad_study_arguments_are_named(tiny_checkpoints, tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        attention_study(tiny_checkpoints["rays"], tmp_path, progress=False, **kwargs)


# ----------------------------------------------------------------------------- a sweep's table


def test_overlap_table_averages_seeds_per_setting_and_names_failures():
    def entry(emb, seed, mse, status="ok"):
        e = {"run": f"sw/input_emb={emb},seed={seed}", "overrides": {"input_emb": emb, "seed": str(seed)},
             "seed": seed, "status": status}
        return {**e, "mse_on_overlaps": mse, "input_emb": emb} if status == "ok" else {**e, "reason": "ValueError: broken"}

    results = {str(i): e for i, e in enumerate([
        entry("rays", 0, 0.010), entry("rays", 1, 0.020), entry("cam_idx_fourier", 0, 0.050),
        entry("cam_idx_fourier", 1, None, status="failed"), entry("fourier", 0, 0.030),
    ])}
    md = overlap_table(results, title="sw")
    rows = table_rows(md, 0)
    assert rows["rays"] == ["0.0150 ± 0.0071", "0: 0.0100, 1: 0.0200", "—", "—", "0.0068"]  # entries without IoU / step 0
    assert rows["cam_idx_fourier"] == ["0.0500", "0: 0.0500", "—", "—", "0.0896"]
    assert rows["fourier"] == ["0.0300", "0: 0.0300", "—", "—", "—"]  # the paper has no number for it
    assert "- cam_idx_fourier, seed 1: ValueError: broken" in md
    assert md.index("| rays |") < md.index("| cam_idx_fourier |") < md.index("| fourier |")  # the paper's order


def table_rows(md: str, which: int) -> dict:
    """{row label: cells} of the which-th markdown table of a page."""
    tables, current = [], None
    for line in md.splitlines():
        if line.startswith("| "):
            if current is None:
                current = {}
                tables.append(current)
            elif not line.startswith("| ---"):
                current[line.split("|")[1].strip()] = [c.strip() for c in line.split("|")[2:-1]]
        else:
            current = None
    return tables[which]


def test_overlap_table_pairs_each_row_with_its_untrained_self_and_the_camera_blind_row():
    from lara.analysis.stats import paired_t

    def entry(emb, seed, mse, untrained, iou):
        return {"run": f"sw/input_emb={emb},seed={seed}", "overrides": {"input_emb": emb, "seed": str(seed)},
                "seed": seed, "status": "ok", "mse_on_overlaps": mse, "input_emb": emb,
                "untrained_mse_on_overlaps": untrained, "best_val_iou": iou}

    runs = [
        # rays: 0.010 / 0.011 / 0.012 below its step-0 self on the seeds that learnt; seed 3 learnt nothing (IoU 1 %)
        entry("rays", 0, 0.020, 0.030, 24.0), entry("rays", 1, 0.022, 0.033, 24.5), entry("rays", 2, 0.024, 0.036, 24.2),
        entry("rays", 3, 0.090, 0.030, 1.0),
        entry("cam_idx_fourier", 0, 0.050, 0.051, 10.0), entry("cam_idx_fourier", 1, 0.060, 0.052, 12.0),
        entry("cam_idx_fourier", 2, 0.055, 0.050, 11.0), entry("cam_idx_fourier", 3, 0.052, 0.050, 9.0),
        # the camera-blind row learnt nothing and is still the reference
        entry("fourier", 0, 0.050, 0.052, 0.1), entry("fourier", 1, 0.049, 0.051, 0.2), entry("fourier", 2, 0.052, 0.050, 0.1),
    ]
    md = overlap_table({str(i): e for i, e in enumerate(runs)}, title="sw", learnt_floor=5.0)
    first = table_rows(md, 0)
    untrained = [0.030, 0.033, 0.036, 0.030]  # every seed's step 0, the one that learnt nothing included
    assert first["rays"][2] == f"{statistics.fmean(untrained):.4f} ± {statistics.stdev(untrained):.4f}"
    assert first["rays"][3] == "24.0, 24.5, 24.2, 1.0"
    paired = table_rows(md, 1)

    def cell(test):
        low, high = test.interval(0.95)
        return f"{test.mean:+.4f} [{low:+.4f}, {high:+.4f}], p = {test.p:.2g}, {test.n} seeds"

    # rays: seeds 0-2 learnt: mean -0.011, sd 0.001, half-width t(0.975, 2) x 0.001 / sqrt(3) = 0.0025
    assert paired["rays"][0] == "3 of 4"
    assert paired["rays"][1] == "-0.0110 [-0.0135, -0.0085], p = 0.0027, 3 seeds"
    assert paired["rays"][1] == cell(paired_t([-0.010, -0.011, -0.012]))
    assert paired["rays"][2] == cell(paired_t([0.020 - 0.050, 0.022 - 0.049, 0.024 - 0.052]))
    assert paired["fourier"] == ["3 of 3", paired["fourier"][1], "(the camera-blind row)"]
    assert paired["cam_idx_fourier"][0] == "4 of 4"
    # the paper's claim on the seeds both learnt (0-2): rays lower on each, p < 0.05
    claim = paired_t([0.020 - 0.050, 0.022 - 0.060, 0.024 - 0.055])
    assert claim.p < 0.05
    assert "rays − cam_idx_fourier per seed 0: -0.0300, 1: -0.0380, 2: -0.0310" in md
    assert "**reproduced**" in md
    # reversed, and one seed: undecided with the reason
    swapped = [dict(e, mse_on_overlaps=0.1 - e["mse_on_overlaps"]) if e["input_emb"] == "rays" else e for e in runs]
    assert "**reversed**" in overlap_table({str(i): e for i, e in enumerate(swapped)}, title="sw")
    one = [e for e in runs if e["seed"] == 0]
    md_one = overlap_table({str(i): e for i, e in enumerate(one)}, title="sw")
    assert "**undecided** (1 seed(s) in common, a paired test needs 2)" in md_one
    assert table_rows(md_one, 1)["rays"][1] == "— (1 seed in common)"
    # a sweep without the camera-blind row says so
    no_blind = [e for e in runs if e["input_emb"] != "fourier"]
    assert table_rows(overlap_table({str(i): e for i, e in enumerate(no_blind)}, title="sw"), 1)["rays"][2] == \
        "— (no camera-blind row in this sweep)"


@pytest.fixture(scope="module")
def tiny_attention_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("attention_sweep")
    run_cli(["-m", "experiment=tiny", "input_emb=rays,cam_idx_fourier", "seed=0,1", "run_test=false",
             "hydra.sweep.dir=sw"], root)
    return root


@pytest.mark.slow  # a four-point multirun sweep in a subprocess
def test_sweep_study_tables_every_run_and_resumes(tiny_attention_sweep, monkeypatch):
    root = tiny_attention_sweep
    proc = run_cli(["sweep_dir=sw", "num_plot_samples=0", "progress=false", "docs_dir=docs"], root, script="attention.py")
    out = root / "sw" / "attention"
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 4 and all(e["status"] == "ok" for e in results.values())
    for key, e in results.items():  # each entry is that run's own study, of its best checkpoint
        record = json.loads((out / key / "attention.json").read_text())
        assert record["mse_on_overlaps"] == e["mse_on_overlaps"] and record["checkpoint"].endswith(".ckpt")
        assert "/checkpoints/" in e["checkpoint"] and e["input_emb"] == e["overrides"]["input_emb"]
    md = (out / "attention.md").read_text()
    assert md in proc.stdout
    rays = sorted(e["mse_on_overlaps"] for e in results.values() if e["input_emb"] == "rays")
    row = next(line for line in md.splitlines() if line.startswith("| rays |"))
    assert f"{np.mean(rays):.4f} ± {np.std(rays, ddof=1):.4f}" in row and "0.0068" in row
    page = (root / "docs" / "sw_attention.md").read_text()
    assert "- Command: `python src/attention.py sweep_dir=sw num_plot_samples=0 progress=false docs_dir=docs`" in page
    assert "summed over 4 evaluations" in page and "- The checkpoints: `python src/train.py -m sweep=sw" in page
    assert page.endswith(md)

    calls = []
    monkeypatch.setattr(study_module, "attention_study", lambda *a, **k: calls.append(a) or {
        "mse_on_overlaps": 0.5, "input_emb": "x", "num_samples": 1, "wall_time_s": 0.0})
    attention_over_sweep(root / "sw", num_plot_samples=0, progress=False)
    assert calls == []  # every run studied already with the same checkpoint and settings
    attention_over_sweep(root / "sw", num_samples=1, num_plot_samples=0, progress=False)
    assert len(calls) == 8  # other settings: studied again, each run trained and at step 0


def test_the_cli_wants_one_checkpoint_or_one_sweep(tmp_path):
    for args in ([], ["ckpt_path=a.ckpt", "sweep_dir=sw"]):
        proc = run_cli(args, tmp_path, script="attention.py", check=False)
        assert proc.returncode != 0
        assert "give exactly one of ckpt_path=<file.ckpt> and sweep_dir=<multirun dir>" in proc.stderr
    proc = run_cli(["ckpt_path=a.ckpt", "docs_dir=docs"], tmp_path, script="attention.py", check=False)
    assert proc.returncode != 0 and "docs_dir= writes the page of a sweep's study: give sweep_dir=" in proc.stderr
    with pytest.raises(ValueError, match="sweep_dir: .* has no finished"):
        (tmp_path / "empty").mkdir()
        attention_over_sweep(tmp_path / "empty")


# ----------------------------------------------------------------------------- notebook


@pytest.mark.slow
def test_notebook_executes_on_two_tiny_checkpoints(tiny_checkpoints, tmp_path, monkeypatch):
    notebook = nbformat.read(REPO / "notebooks" / "attention_study.ipynb", as_version=4)
    paths = [str(tiny_checkpoints[e]) for e in ("rays", "cam_idx_fourier")]
    monkeypatch.setenv("LARA_ATTENTION_CKPTS", os.pathsep.join(paths))
    monkeypatch.setenv("LARA_ATTENTION_OUT", str(tmp_path / "studies"))
    monkeypatch.setenv("LARA_ATTENTION_NUM_SAMPLES", "2")
    monkeypatch.setenv("PYTHONPATH", str(REPO / "src"))
    NotebookClient(notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    text = "".join(o.get("text", "") + str(o.get("data", {}).get("text/markdown", ""))
                   for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs)
    assert "| rays |" in text and "| cam_idx_fourier |" in text and "0.0068" in text and "0.0896" in text
    images = sum("image/png" in o.get("data", {}) for cell in notebook.cells if cell.cell_type == "code"
                 for o in cell.outputs)
    assert images >= 3  # reprojections, single polar plots, per-head polar plots: side by side
    for label in ("rays", "cam_idx_fourier"):
        assert json.loads((tmp_path / "studies" / label / "attention.json").read_text())["num_samples"] == 2
