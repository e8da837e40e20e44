"""The official LaRa model's train step against ours, in one process, same inputs.

    python benchmarks/bench_official.py --official /path/to/valeoai-LaRa --threads 2

The official model is built from its own repository's configs (configs/model/LaRa.yaml with the
experiment LaRa_inCamrays_outCoord: EfficientNet-B4 at stride 8, 256 x 256 latents, 200 x 200
coordinate + radius queries) and imported from that checkout; nothing of it is copied here. It
needs three packages this project does not install; put them beside it, e.g.

    git clone https://github.com/valeoai/LaRa /tmp/official-lara
    pip install --no-deps --target /tmp/official-deps efficientnet_pytorch==0.7.1 einops fairscale
    PYTHONPATH=/tmp/official-deps python benchmarks/bench_official.py --official /tmp/official-lara

Weights are random on both sides (the official EfficientNet is built with `from_name` instead of
`from_pretrained`, which would download), because weights change neither sizes nor times. A step
is forward + loss + backward + optimiser step, each side with its own code's loss and optimiser
(official: torch AdamW; ours: the fused AdamW of lara.training.module), batch 1 x 6 x 224 x 480.
The two models' steps alternate (official, ours, official, ...) so that a change of the shared
machine's speed falls on both; the medians and their ratio are printed. With --compile a third
side joins the rotation: ours under torch.compile (training's `compile=true`), the same weights
and inputs, compiled in a warm-up whose time is printed apart.

Each side's minor page faults a step are printed too: glibc's malloc gives large freed blocks back
to the system and every step touches them anew, which costs the official step much more than ours
on the 2-core CPU (docs/performance.md). The process is set up as training sets up its own: with
`malloc=auto` (the default; lara.training.malloc) glibc keeps freed memory, for both sides alike;
the override `malloc=system` leaves glibc as it is.

Last, what the step could be: the FLOPs of one step of each side (forward + backward, counted as
profile_step.py counts them, and by operator) and the GFLOP/s of a large matmul measured in the same run, before and
after the steps; from them each step against its FLOPs at that rate, and the rate our step would
need to be 3x faster than the official one.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from bench_gpu import compose_experiment, random_batch
from profile_step import FLOP_FORMULAS, matmul_gflops
from lara.geometry import BevGrid
from lara.training.build import build_model
from lara.training.malloc import apply_malloc
from lara.training.module import make_adamw

OFFICIAL_EXPERIMENT = "LaRa_inCamrays_outCoord"  # rays in, coordinates + radius out: our paper_setting2_vis0


def official_model(repo: Path) -> torch.nn.Module:
    """The official LaRa nn.Module, instantiated from the repository's own model, experiment and
    grid configs (merged here with OmegaConf: its train.yaml also pulls logging plugins)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    configs = repo / "configs"
    if not (configs / "model" / "LaRa.yaml").is_file():
        raise SystemExit(f"--official {repo}: not a checkout of valeoai/LaRa (no configs/model/LaRa.yaml)")
    try:
        from efficientnet_pytorch import EfficientNet
        import einops, fairscale  # noqa: F401  (imported by the official model's modules)
    except ImportError as error:
        raise SystemExit(f"the official model needs {error.name}: pip install --no-deps --target DIR "
                         "efficientnet_pytorch==0.7.1 einops fairscale, then PYTHONPATH=DIR") from error
    sys.path.insert(0, str(repo))  # its package, semanticbev, for instantiate
    # Random weights without a download: from_pretrained(name, weights_path=None) fetches the file.
    EfficientNet.from_pretrained = classmethod(lambda cls, name, **kwargs: cls.from_name(name))

    experiment = OmegaConf.load(configs / "experiment" / f"{OFFICIAL_EXPERIMENT}.yaml")
    cfg = OmegaConf.create({"model": OmegaConf.load(configs / "model" / "LaRa.yaml"),
                            "grid_conf": OmegaConf.load(configs / "grid_conf" / "lift_splat_shoot.yaml")})
    cfg = OmegaConf.merge(cfg, {"model": experiment.model})
    cfg.model.net.cam_encoder.weights_path = None
    return instantiate(cfg.model.net)


def minor_faults() -> int:
    """This process's minor page faults so far (0 where the platform does not count them)."""
    try:
        import resource
    except ImportError:  # Windows
        return 0
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--official", type=Path, required=True, help="a checkout of github.com/valeoai/LaRa")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3, help="timed steps of each model (after one warm-up each)")
    parser.add_argument("--compile", action="store_true", help="also time our step under torch.compile")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of our model, e.g. latents.N=128 or malloc=system")
    args = parser.parse_args(argv)
    cfg = compose_experiment("paper_setting2_vis0", args.overrides)
    malloc = apply_malloc(cfg.malloc)  # as training sets up its process; here for both sides
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    grid = BevGrid.from_config(cfg.grid)
    ours = build_model(cfg, num_cameras=6, grid=grid, num_outputs=1, image_size=tuple(cfg.data.image_size)).train()
    theirs = official_model(args.official).train()
    print("(the official EfficientNet above was built with from_name: random weights, nothing downloaded)")
    images, intrinsics, cam_to_ego, target = random_batch(1, 6, cfg.data.image_size, grid.shape, "cpu")
    rots, trans = cam_to_ego[..., :3, :3].contiguous(), cam_to_ego[..., :3, 3].contiguous()  # [B, C, 3, 3], [B, C, 3]
    pos_weight = torch.tensor(cfg.optim.pos_weight)

    def step_fn(model, optimiser, forward):
        def step():
            logits = forward()
            if logits.shape[-2:] != target.shape[-2:]:
                raise SystemExit(f"{type(model).__name__} gives logits {list(logits.shape)}, the grid is {list(target.shape)}")
            loss = F.binary_cross_entropy_with_logits(logits, target, pos_weight=pos_weight)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
        return step

    forwards = {"official": lambda: theirs(images, rots, trans, intrinsics), "ours": lambda: ours(images, intrinsics, cam_to_ego)}
    steps = {
        "official": step_fn(theirs, torch.optim.AdamW(theirs.parameters(), lr=5e-4, weight_decay=1e-7), forwards["official"]),
        "ours": step_fn(ours, make_adamw(ours.parameters(), lr=5e-4, weight_decay=1e-7), forwards["ours"]),
    }
    if args.compile:
        compiled = copy.deepcopy(ours)
        compiled.compile()  # in place, as training compiles: the state dict keeps its keys
        steps["ours, compiled"] = step_fn(compiled, make_adamw(compiled.parameters(), lr=5e-4, weight_decay=1e-7),
                                          lambda: compiled(images, intrinsics, cam_to_ego))
    count = lambda m: sum(p.numel() for p in m.parameters()) / 1e6
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, batch 1 x 6 x {list(cfg.data.image_size)}, "
          f"grid {list(grid.shape)}; parameters: official {count(theirs):.2f} M, ours {count(ours):.2f} M")
    flops = {}
    for name, forward in forwards.items():
        with FlopCounterMode(display=False, custom_mapping=FLOP_FORMULAS) as counter:
            F.binary_cross_entropy_with_logits(forward(), target, pos_weight=pos_weight).backward()
        flops[name] = counter.get_total_flops()
        by_op = sorted(counter.get_flop_counts()["Global"].items(), key=lambda item: -item[1])
        print(f"{name}: GFLOP of one step by operator: "
              + ", ".join(f"{op.__name__} {n / 1e9:.2f}" for op, n in by_op if n > 0))
    ours.zero_grad(set_to_none=True)
    theirs.zero_grad(set_to_none=True)
    rate_before = matmul_gflops()
    times = {name: [] for name in steps}
    faults = {name: [] for name in steps}
    for name, step in steps.items():
        start = time.perf_counter()
        step()  # warm-up (compiles the compiled side's forward and backward)
        print(f"{name}: warm-up step {time.perf_counter() - start:.1f} s", flush=True)
    for _ in range(args.steps):
        for name, step in steps.items():
            start, start_faults = time.perf_counter(), minor_faults()
            step()
            times[name].append(time.perf_counter() - start)
            faults[name].append(minor_faults() - start_faults)
    median = {name: statistics.median(t) for name, t in times.items()}
    for name, t in times.items():
        print(f"{name}: {median[name]:.3f} s per step (median of {len(t)}: {', '.join(f'{x:.2f}' for x in t)}); "
              f"{statistics.median(faults[name]):,.0f} minor page faults a step")
    print(f"malloc: {malloc} (both sides)")
    print(f"official / ours = {median['official'] / median['ours']:.2f}x")
    if args.compile:
        print(f"official / ours, compiled = {median['official'] / median['ours, compiled']:.2f}x")
    # The matmul rate moves on a shared machine: measured before and after, the bound takes the higher.
    rate_after = matmul_gflops()
    rate = max(rate_before, rate_after)
    print(f"FLOPs of one step (forward + backward): official {flops['official'] / 1e9:.1f} G, ours {flops['ours'] / 1e9:.1f} G; "
          f"matmul 2048^3 fp32: {rate_before:.1f} GFLOP/s before the steps, {rate_after:.1f} after")
    for name, t in median.items():
        bound = flops["official" if name == "official" else "ours"] / 1e9 / rate
        print(f"{name}: step / (its FLOPs at {rate:.1f} GFLOP/s) = {t:.3f} / {bound:.3f} s = {t / bound:.2f}x")
    target = median["official"] / 3
    print(f"3x the official step = {target:.3f} s: our FLOPs at {flops['ours'] / 1e9 / target:.1f} GFLOP/s, "
          f"{flops['ours'] / 1e9 / target / rate:.2f}x the matmul rate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
