"""Where a train step's time goes, by module, against its FLOPs and this machine's matmul rate.

    python benchmarks/profile_step.py --threads 2                      # LaRa, paper config, batch 1
    python benchmarks/profile_step.py --threads 2 --experiment tiny     # a quick look
    python benchmarks/profile_step.py --threads 2 model=lift_splat --experiment lift_splat_setting2_vis0
    python benchmarks/profile_step.py --threads 2 --compile --ops 15   # compiled: the step's top operators

One process, random weights and inputs (the config composed from conf/ as training composes it, and
the process's malloc set as training sets it: `malloc=system` to leave glibc as it is).
Printed: the GFLOP/s of a large fp32 matmul measured in the same run (before and after the steps); the FLOPs of one train step
(forward + backward, counted by torch's FlopCounterMode, with this file's formulas for what it miscounts:
a grouped convolution's backward and the CPU attention kernels); then per top-level module (each call
replayed alone, forward + backward) its seconds, share of the step, GFLOPs and the rate it
reaches, and the optimiser step. The last line compares the step with its FLOPs at the matmul rate: a
step within 2x of that bound spends its time computing, not waiting on memory or overheads.
--ops N adds the N operators of one step that take the most time (torch.profiler, self time: the
generated kernels of a compiled step show as one "CompiledFxGraph" row per graph). --compile times
the step under torch.compile (as training's compile=true; the first steps compile, untimed) and,
since replaying a module alone would run it eager, prints the operators instead of the module table.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections import defaultdict

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from bench_gpu import compose_experiment, random_batch
from lara.geometry import BevGrid
from lara.training.build import build_model
from lara.training.malloc import apply_malloc
from lara.training.module import make_adamw


def random_train_step(cfg, batch: int):
    """An experiment's model (random weights, train mode), its AdamW, forward_backward() of one random
    CPU batch (loss, zero_grad, backward; the optimiser step is the caller's) and the batch's inputs."""
    grid = BevGrid.from_config(cfg.grid)
    cameras = len(cfg.data.get("cameras") or range(6))
    model = build_model(cfg, num_cameras=cameras, grid=grid, num_outputs=1, image_size=tuple(cfg.data.image_size)).train()
    optimiser = make_adamw(model.parameters(), lr=1e-4, weight_decay=1e-7)
    images, intrinsics, cam_to_ego, target = random_batch(batch, cameras, cfg.data.image_size, grid.shape, "cpu")

    def forward_backward():
        loss = F.binary_cross_entropy_with_logits(model(images, intrinsics, cam_to_ego), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()

    return model, optimiser, forward_backward, (images, intrinsics, cam_to_ego)


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * n**3 / statistics.median(times) / 1e9


def conv_backward_flops(grad_out_shape, x_shape, w_shape, _bias, _stride, _padding, _dilation, transposed,
                        _output_padding, _groups, output_mask, out_shape=None, **kwargs) -> int:
    """FLOPs of a convolution's backward: each of grad_input and grad_weight costs its forward,
    2 x every output element x its (C_in / groups) x k x k. torch's own formula leaves the groups
    out (measured: a depthwise 3 x 3 conv's backward counted 22x), which makes EfficientNet's
    depthwise convolutions look 15x costlier than they are."""
    macs = math.prod(x_shape if transposed else grad_out_shape) * math.prod(w_shape[1:])
    return 2 * macs * (int(bool(output_mask[0])) + int(bool(output_mask[1])))


def attention_flops(query_shape, key_shape, value_shape, *_args, out_shape=None, **_kwargs) -> int:
    """FLOPs of the CPU flash attention's forward: scores = q @ k^T, then scores @ v, 2 x b x h x
    s_q x s_k x (d_q + d_v). torch's counter has formulas for the CUDA kernels only, so without this
    every SDPA of a CPU step counts 0 (the paper step's three attentions, 47 GFLOP, went uncounted)."""
    b, h, s_q, d_q = query_shape
    s_k, d_v = key_shape[-2], value_shape[-1]
    return 2 * b * h * s_q * s_k * (d_q + d_v)


def attention_backward_flops(_grad_out_shape, query_shape, key_shape, value_shape, *_args, out_shape=None,
                             **_kwargs) -> int:
    """FLOPs of the CPU flash attention's backward, counted as torch counts the CUDA flash kernels':
    the scores recomputed (q @ k^T), then grad_scores = grad_out @ v^T, grad_v, grad_q and grad_k:
    five products of the forward's sizes."""
    b, h, s_q, d_q = query_shape
    s_k, d_v = key_shape[-2], value_shape[-1]
    return 2 * b * h * s_q * s_k * (3 * d_q + 2 * d_v)


FLOP_FORMULAS = {
    torch.ops.aten.convolution_backward: conv_backward_flops,
    torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: attention_flops,
    torch.ops.aten._scaled_dot_product_flash_attention_for_cpu_backward: attention_backward_flops,
}


def captured_calls(model: torch.nn.Module, run) -> list[tuple[str, torch.nn.Module, tuple, dict]]:
    """(name, module, args, kwargs) of every call of each top-level child during run() (the elements of a
    ModuleList under its name), the tensors detached so each call can be replayed on its own."""
    calls, handles = [], []

    def keep(name):
        def hook(module, args, kwargs):
            clone = lambda t: t.detach().clone().requires_grad_(t.is_floating_point()) if torch.is_tensor(t) else t
            calls.append((name, module, tuple(clone(a) for a in args), {k: clone(v) for k, v in kwargs.items()}))
        return hook

    for name, child in model.named_children():
        for part in (child if isinstance(child, torch.nn.ModuleList) else [child]):
            handles.append(part.register_forward_pre_hook(keep(name), with_kwargs=True))
    run()
    for h in handles:
        h.remove()
    return calls


def replay(module, args, kwargs) -> None:
    """Forward and backward of one module call on its own (backward of the sum of its tensor outputs)."""
    out = module(*args, **kwargs)
    outs = [o for o in (out if isinstance(out, (tuple, list)) else [out]) if torch.is_tensor(o) and o.requires_grad]
    if outs:
        torch.autograd.backward([o.float().sum() for o in outs])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiment", default="paper_setting2_vis0")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--steps", type=int, default=2, help="timed steps (after one warm-up)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--compile", action="store_true", help="the step under torch.compile (implies --ops 15)")
    parser.add_argument("--ops", type=int, default=0, help="print the N operators with the most self time")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. latents.N=128")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = compose_experiment(args.experiment, args.overrides)
    malloc = apply_malloc(cfg.malloc)  # as training sets up its process (the override malloc=system: glibc as it is)
    model, optimiser, forward_backward, (images, intrinsics, cam_to_ego) = random_train_step(cfg, args.batch)
    cameras, grid = images.shape[1], BevGrid.from_config(cfg.grid)

    rate_before = matmul_gflops()
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, {args.experiment} {args.overrides}, "
          f"batch {args.batch} x {cameras} x {list(cfg.data.image_size)}, grid {list(grid.shape)}, malloc {malloc}")

    counter = FlopCounterMode(display=False, custom_mapping=FLOP_FORMULAS)
    with counter:
        forward_backward()  # also the warm-up (counted eager: compiling does not change the FLOPs)
    total_flops = counter.get_total_flops()
    if args.compile:
        model.compile()  # in place, as training's compile=true
        start = time.perf_counter()
        for _ in range(2):  # forward and backward compile on the first; the second settles
            forward_backward()
        print(f"torch.compile: the first two steps (compiling) {time.perf_counter() - start:.1f} s")

    steps, optim = [], []
    for _ in range(args.steps):
        start = time.perf_counter()
        forward_backward()
        mid = time.perf_counter()
        optimiser.step()
        end = time.perf_counter()
        steps.append(end - start)
        optim.append(end - mid)
    step = statistics.median(steps)
    print(f"train step{' (compiled)' if args.compile else ''}: {step:.3f} s (median of {args.steps}); "
          f"FLOPs {total_flops / 1e9:.1f} G ({total_flops / 1e9 / step:.1f} GFLOP/s achieved)")
    if args.ops or args.compile:
        print_top_operators(lambda: (forward_backward(), optimiser.step()), args.ops or 15)
    if args.compile:
        print_bound(step, total_flops, rate_before)
        return 0

    # Each module's calls replayed alone (forward + backward with respect to its inputs and weights):
    # time and FLOPs per module, whose sum is close to the step's.
    calls = captured_calls(model, lambda: model(images, intrinsics, cam_to_ego))
    seconds, gflops = defaultdict(float), defaultdict(float)
    for name, module, a, kw in calls:
        replay(module, a, kw)  # warm-up
        with FlopCounterMode(display=False, custom_mapping=FLOP_FORMULAS) as c:
            replay(module, a, kw)
        gflops[name] += c.get_total_flops() / 1e9
        runs = []
        for _ in range(args.steps):
            start = time.perf_counter()
            replay(module, a, kw)
            runs.append(time.perf_counter() - start)
        seconds[name] += statistics.median(runs)
    model.zero_grad(set_to_none=True)
    print("| module (forward + backward, alone) | s | share of the step | GFLOP | GFLOP/s |\n| --- | ---: | ---: | ---: | ---: |")
    for name in seconds:
        print(f"| {name} | {seconds[name]:.3f} | {100 * seconds[name] / step:.0f} % | {gflops[name]:.2f} | "
              f"{gflops[name] / max(seconds[name], 1e-9):.1f} |")
    opt = statistics.median(optim)
    print(f"| optimiser (AdamW step) | {opt:.3f} | {100 * opt / step:.0f} % | | |")
    print(f"| rest (loss, glue) | {max(0.0, step - opt - sum(seconds.values())):.3f} | | | |")
    print_bound(step, total_flops, rate_before)
    return 0


def print_top_operators(step, rows: int) -> None:
    """One step under torch.profiler: the operators with the most self time."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    print(f"one step's top {rows} operators by self time (torch.profiler):")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows, max_name_column_width=60))


def print_bound(step: float, total_flops: float, rate_before: float) -> None:
    # Measured again at the end: on a shared machine the rate moves (80-177 GFLOP/s at 2 threads within
    # minutes here); the bound takes the higher, what the machine was seen to do.
    rate_after = matmul_gflops()
    rate = max(rate_before, rate_after)
    print(f"matmul 2048^3 fp32: {rate_before:.1f} GFLOP/s before the steps, {rate_after:.1f} after (the bound takes the higher)")
    bound = total_flops / 1e9 / rate
    print(f"step / (FLOPs at the matmul rate) = {step:.3f} / {bound:.3f} s = {step / bound:.2f}x")


if __name__ == "__main__":
    raise SystemExit(main())
