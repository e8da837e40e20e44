"""Parameter counts and CPU train-step times of the LaRa model (one thread).

    OMP_NUM_THREADS=1 python benchmarks/bench_model.py                 # everything
    OMP_NUM_THREADS=1 python benchmarks/bench_model.py --skip-paper-step

Configs measured:
- paper: EfficientNet-B4, N = M = 256, L = 4, 32/16/16 heads, 200 x 200 grid, query_downsample 1,
  6 x 224 x 480 images (the official model has about 11.8 M parameters);
- cpu-default: what conf/train.yaml trains by default (encoder=cpu, grid=cpu);
- cpu-proposal: a lighter variant for a CPU budget (6 x 56 x 120, grid 100 x 100, 50 x 50 queries).
A train step is forward + BCE + backward + AdamW step on random inputs; "what dominates" is
read from separate forward+backward timings of the encoder and the BEV CNN.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from omegaconf import OmegaConf

from lara.geometry import BevGrid, camera_rotation, rigid_transform
from lara.model.lara import LaRa

CONF = Path(__file__).resolve().parents[1] / "conf"
YAWS = (55.0, 0.0, -55.0, 110.0, 180.0, -110.0)  # the nuScenes camera order

CONFIGS = {
    "paper": dict(
        encoder="efficientnet_b4", input_emb="rays", query="coords_radial", grid="setting2", image_size=(224, 480),
        model=dict(embed_dim=128, num_latents=256, latent_dim=256, num_layers=4, cross_heads=32, self_heads=16,
                   decoder_heads=16, query_dim=256, query_downsample=1, bev_cnn_width=64),
    ),
    "cpu-default": dict(
        encoder="cpu", input_emb="rays", query="coords_radial", grid="cpu", image_size=(56, 120),
        model=dict(embed_dim=128, num_latents=64, latent_dim=128, num_layers=2, cross_heads=1, self_heads=4,
                   decoder_heads=4, query_dim=128, query_downsample=2, bev_cnn_width=32, latent_init_std=1.0,
                   residual_decoder=True, azimuth_bias_kappa=8.0),
    ),
    "cpu-proposal": dict(
        encoder="cpu", input_emb="rays", query="coords_radial", grid="cpu", image_size=(56, 120),
        model=dict(embed_dim=64, num_latents=64, latent_dim=128, num_layers=2, cross_heads=4, self_heads=4,
                   decoder_heads=4, query_dim=64, query_downsample=2, bev_cnn_width=8, latent_init_std=1.0,
                   residual_decoder=True, azimuth_bias_kappa=8.0),
    ),
}


def build(name: str, cameras: int = 6) -> LaRa:
    cfg = CONFIGS[name]
    grid = BevGrid.from_config(OmegaConf.load(CONF / "grid" / f"{cfg['grid']}.yaml"))
    q = cfg["model"]["query_downsample"]
    encoder_cfg = OmegaConf.load(CONF / "encoder" / f"{cfg['encoder']}.yaml")
    encoder_cfg.pretrained = False  # weights do not change sizes or times; no network here
    return LaRa(
        encoder=instantiate(encoder_cfg),
        input_embedding=instantiate(OmegaConf.load(CONF / "input_emb" / f"{cfg['input_emb']}.yaml"), num_cameras=cameras),
        query_embedding=instantiate(
            OmegaConf.load(CONF / "query" / f"{cfg['query']}.yaml"), grid_shape=(grid.shape[0] // q, grid.shape[1] // q)
        ),
        grid=grid,
        num_outputs=1,
        num_cameras=cameras,
        image_size=cfg["image_size"],
        **cfg["model"],
    )


def random_batch(batch: int, image_size, cameras: int = 6):
    h, w = image_size
    k = torch.tensor([[w / 2.0, 0.0, (w - 1) / 2], [0.0, w / 2.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    poses = torch.stack(
        [torch.tensor(rigid_transform(camera_rotation(y), (1.0, 0.0, 1.5)), dtype=torch.float32) for y in YAWS[:cameras]]
    )
    return (
        torch.randn(batch, cameras, 3, h, w),
        k.expand(batch, cameras, 3, 3).clone(),
        poses.expand(batch, -1, -1, -1).clone(),
    )


def timed(fn, repeats: int) -> float:
    """Median seconds of fn() after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def count(module: torch.nn.Module) -> float:
    return sum(p.numel() for p in module.parameters() if p.requires_grad) / 1e6


def report_parameters(name: str, model: LaRa) -> None:
    attention = count(model) - count(model.encoder) - count(model.bev_cnn)
    print(
        f"[{name}] parameters: {count(model):.3f} M (encoder {count(model.encoder):.3f} M, "
        f"embeddings + attention {attention:.3f} M, BEV CNN {count(model.bev_cnn):.3f} M)"
    )


def report_step(name: str, model: LaRa, batch: int, repeats: int) -> None:
    cfg = CONFIGS[name]
    images, intrinsics, cam_to_ego = random_batch(batch, cfg["image_size"])
    target = (torch.rand(batch, 1, *model.grid.shape) > 0.9).float()
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)
    model.train()

    def step():
        loss = F.binary_cross_entropy_with_logits(model(images, intrinsics, cam_to_ego), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    total = timed(step, repeats)
    flat = images.flatten(0, 1)
    encoder = timed(lambda: model.encoder(flat).sum().backward(), repeats)
    bev_in = torch.randn(batch, model.mlp_bev[-1].out_features, *model.grid.shape)
    bev_cnn = timed(lambda: model.bev_cnn(bev_in).sum().backward(), repeats)
    print(
        f"[{name}] train step, batch {batch} x {images.shape[1]} x {tuple(images.shape[-2:])}, grid "
        f"{model.grid.shape}, queries {model.query_shape}: {total:.3f} s (median of {repeats}); "
        f"fwd+bwd encoder {encoder:.3f} s, BEV CNN {bev_cnn:.3f} s, rest (embeddings, attention, "
        f"optimiser) ~{max(total - encoder - bev_cnn, 0.0):.3f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed CPU-config steps (after one warm-up)")
    parser.add_argument("--skip-paper-step", action="store_true", help="only count the paper config's parameters")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}")

    paper = build("paper")
    report_parameters("paper", paper)
    for name in ("cpu-default", "cpu-proposal"):
        model = build(name)
        report_parameters(name, model)
        report_step(name, model, batch=4, repeats=args.repeats)
    if not args.skip_paper_step:
        report_step("paper", paper, batch=1, repeats=1)


if __name__ == "__main__":
    main()
