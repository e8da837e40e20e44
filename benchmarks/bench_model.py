"""Parameter counts, CPU train-step times and peak memory of a model (LaRa or a baseline).

    OMP_NUM_THREADS=1 python benchmarks/bench_model.py                 # everything, one thread
    python benchmarks/bench_model.py --threads 2 --model lift_splat    # a baseline (cvt, simple_bev)
    python benchmarks/bench_model.py --threads 2 --skip-paper-step     # the CPU demo on 2 threads
    python benchmarks/bench_model.py --skip-paper-step decoder.query_dim=128   # any override
    python benchmarks/bench_model.py --threads 2 --skip-paper-step --compile   # torch.compile
    python benchmarks/bench_model.py --threads 2 --skip-paper-step --unfused   # the for-loop AdamW

Configs measured, composed from conf/ exactly as training composes them (so they never drift; the
process's `malloc` set as training sets it, `malloc=system` to leave glibc as it is):
- paper: the model's paper-scale experiment (PAPER_EXPERIMENTS; LaRa's is `paper_setting2_vis0`:
  EfficientNet-B4, N = M = 256, L = 4, 200 x 200 grid, 6 x 224 x 480 images; the official model
  has about 11.8 M parameters);
- cpu-default: what `python src/train.py model=<model>` trains (the CPU twin: MobileNetV3-small,
  6 x 56 x 120, 100 x 100 grid).
Extra command-line overrides apply to both. A train step is forward + BCE + backward + AdamW step
on random inputs; for LaRa, "what dominates" is read from separate forward+backward timings of
the encoder and the BEV CNN. The peak memory is the process's peak resident set after each step:
the CPU twin is measured first and is far smaller, so the paper line's peak is the paper step's.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from omegaconf import open_dict

from lara.geometry import BevGrid, camera_rotation, rigid_transform
from lara.model.lara import LaRa
from lara.paths import CONF_DIR
from lara.training.build import build_model
from lara.training.malloc import apply_malloc
from lara.training.module import make_adamw

YAWS = (55.0, 0.0, -55.0, 110.0, 180.0, -110.0)  # the nuScenes camera order
# Each model's paper-scale experiment (conf/experiment/), in the setting of its Table 1 row.
PAPER_EXPERIMENTS = {
    "lara": "paper_setting2_vis0",
    "lift_splat": "lift_splat_setting2_vis0",
    "cvt": "cvt_setting2_vis40",
    "simple_bev": "simple_bev_setting2_vis0",
}


def config_overrides(name: str, model: str) -> list[str]:
    """The overrides of config `name` (paper | cpu-default) for `model`."""
    if name == "paper":
        return [f"experiment={PAPER_EXPERIMENTS[model]}"]
    return [] if model == "lara" else [f"model={model}"]


def build(name: str, overrides: list[str], cameras: int = 6, model_name: str = "lara") -> tuple[torch.nn.Module, BevGrid, tuple[int, int]]:
    # Weights do not change sizes or times, and there is no network here: no download, and not the
    # default recipe's encoder pretraining (minutes) either.
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=[*config_overrides(name, model_name), "encoder.pretrained=false", *overrides])
    with open_dict(cfg):
        cfg.encoder_pretraining = None
    apply_malloc(cfg.malloc)  # as training sets up its process (the override malloc=system: glibc as it is)
    image_size = tuple(cfg.data.image_size)
    grid = BevGrid.from_config(cfg.grid)
    model = build_model(cfg, num_cameras=cameras, grid=grid, num_outputs=1,
                        image_size=image_size)
    return model, grid, image_size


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


def peak_rss_gib() -> float:
    """The process's peak resident memory so far (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def report_parameters(name: str, model: torch.nn.Module) -> None:
    if not isinstance(model, LaRa):
        rest = count(model) - count(model.encoder)
        print(f"[{name}] {type(model).__name__} parameters: {count(model):.3f} M (encoder {count(model.encoder):.3f} M, "
              f"the rest {rest:.3f} M)")
        return
    attention = count(model) - count(model.encoder) - count(model.bev_cnn)
    print(
        f"[{name}] parameters: {count(model):.3f} M (encoder {count(model.encoder):.3f} M, "
        f"embeddings + attention {attention:.3f} M, BEV CNN {count(model.bev_cnn):.3f} M)"
    )


def report_step(
    name: str, model: torch.nn.Module, grid: BevGrid, image_size, batch: int, repeats: int, compile: bool = False, fused: bool | None = None
) -> None:
    images, intrinsics, cam_to_ego = random_batch(batch, image_size)
    target = (torch.rand(batch, 1, *grid.shape) > 0.9).float()
    optimiser = make_adamw(model.parameters(), lr=1e-4, weight_decay=1e-5, fused=fused)  # as training does
    print(f"[{name}] optimiser: AdamW, fused={optimiser.defaults['fused']}")
    model.train()
    forward = torch.compile(model) if compile else model

    def step():
        loss = F.binary_cross_entropy_with_logits(forward(images, intrinsics, cam_to_ego), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    if compile:
        # The first call compiles forward and backward: report it apart from the steady step time.
        start = time.perf_counter()
        step()
        print(f"[{name}] torch.compile: first step (compiling) {time.perf_counter() - start:.1f} s")
    total = timed(step, repeats)
    shape = f"batch {batch} x {images.shape[1]} x {tuple(images.shape[-2:])}, grid {grid.shape}"
    if not isinstance(model, LaRa):
        print(f"[{name}] train step, {shape}: {total:.3f} s (median of {repeats}); peak RSS {peak_rss_gib():.2f} GiB")
        return
    flat = images.flatten(0, 1)
    encoder = timed(lambda: model.encoder(flat).sum().backward(), repeats)
    # channels-last, as the BEV features come out of the decoder
    bev_in = torch.randn(batch, *model.grid.shape, model.mlp_bev[-1].out_features).permute(0, 3, 1, 2)
    bev_cnn = timed(lambda: model.bev_cnn(bev_in).sum().backward(), repeats)
    print(
        f"[{name}] train step, {shape}, queries {model.query_shape}: {total:.3f} s (median of {repeats}); "
        f"fwd+bwd encoder {encoder:.3f} s, BEV CNN {bev_cnn:.3f} s, rest (embeddings, attention, "
        f"optimiser) ~{max(total - encoder - bev_cnn, 0.0):.3f} s; peak RSS {peak_rss_gib():.2f} GiB"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=sorted(PAPER_EXPERIMENTS), default="lara",
                        help="the model (conf/model/); its paper config is PAPER_EXPERIMENTS[model]")
    parser.add_argument("--repeats", type=int, default=5, help="timed CPU-config steps (after one warm-up)")
    parser.add_argument("--skip-paper-step", action="store_true", help="only count the paper config's parameters")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--compile", action="store_true", help="time the train step under torch.compile")
    parser.add_argument("--unfused", action="store_true", help="AdamW without fused=True (training fuses it)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides applied to both configs, e.g. latents.N=64")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, model {args.model}, overrides {args.overrides}")

    paper, paper_grid, paper_size = build("paper", args.overrides, model_name=args.model)
    report_parameters(f"paper {PAPER_EXPERIMENTS[args.model]}", paper)
    cpu, cpu_grid, size = build("cpu-default", args.overrides, model_name=args.model)
    report_parameters("cpu-default", cpu)
    fused = False if args.unfused else None
    report_step("cpu-default", cpu, cpu_grid, size, batch=4, repeats=args.repeats, compile=args.compile, fused=fused)
    if not args.skip_paper_step:
        report_step(f"paper {PAPER_EXPERIMENTS[args.model]}", paper, paper_grid, paper_size, batch=1, repeats=1, fused=fused)


if __name__ == "__main__":
    main()
