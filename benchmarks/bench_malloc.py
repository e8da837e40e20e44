"""Train-step time with the system's malloc against training's `malloc=keep` (lara.training.malloc).
With --eval, the forward of evaluation instead (eval mode, no autograd, as src/eval.py's `malloc`).

    python benchmarks/bench_malloc.py --threads 2                          # LaRa, paper config
    python benchmarks/bench_malloc.py --threads 2 --compile                # the same under torch.compile
    python benchmarks/bench_malloc.py --threads 2 --experiment cpu_demo_v1 --steps 8
    python benchmarks/bench_malloc.py --threads 2 --eval --steps 5        # the paper model's evaluation forward

glibc's malloc keeps its defaults only until a process changes them (its thresholds stop adapting
once set), so each side runs in a fresh process of its own: rounds of two child processes, in
turn system, keep / keep, system, each building the model from conf/ as training does (random
weights and inputs), taking two untimed steps (compiling, with --compile) and then --steps timed
ones. Printed per side: the median step, minor page faults a step, system time a step and the
peak resident memory; then each round's keep / system ratio of medians (the two processes of a
round run back to back, so a change of the shared machine's speed falls on both) and their median.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

import torch

from bench_gpu import compose_experiment
from lara.training.malloc import apply_malloc
from profile_step import random_train_step

SIDES = ("system", "keep")


def child(args) -> dict:
    """One side: build, warm up, time --steps train steps (or evaluation forwards); what the parent prints."""
    applied = apply_malloc(args.child)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model, optimiser, forward_backward, inputs = random_train_step(compose_experiment(args.experiment, args.overrides), args.batch)
    if args.compile:
        model.compile()  # in place, as training's compile=true

    if args.eval:
        model.eval()

        def step():
            with torch.inference_mode():  # as Lightning's test loop runs the model
                model(*inputs).sigmoid()
    else:
        def step():
            forward_backward()
            optimiser.step()

    for _ in range(2):  # compiles (forward, backward) under --compile; the heap settles under keep
        step()
    times, faults, system_s = [], [], []
    for _ in range(args.steps):
        before, start = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        step()
        after = resource.getrusage(resource.RUSAGE_SELF)
        times.append(time.perf_counter() - start)
        faults.append(after.ru_minflt - before.ru_minflt)
        system_s.append(after.ru_stime - before.ru_stime)
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # Linux: KiB
    return {"side": applied, "times": times, "faults": faults, "system_s": system_s, "peak_gib": peak_gib}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiment", default="paper_setting2_vis0")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3, help="timed steps in each process (after two untimed)")
    parser.add_argument("--rounds", type=int, default=4, help="pairs of processes (system, keep) in turn")
    parser.add_argument("--compile", action="store_true", help="the step under torch.compile (training's compile=true)")
    parser.add_argument("--eval", action="store_true", help="time evaluation's forward (eval mode, inference_mode), not a train step")
    parser.add_argument("--child", choices=SIDES, help=argparse.SUPPRESS)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. latents.N=128")
    args = parser.parse_args(argv)
    if any(o.lstrip("+~").startswith("malloc=") for o in args.overrides):
        parser.error("bench_malloc.py sets malloc itself (system, then keep, in turn): leave the malloc override out")
    if args.child:
        print(json.dumps(child(args)))
        return 0
    if not sys.platform.startswith("linux"):
        raise SystemExit("bench_malloc.py compares glibc's malloc settings: Linux only")

    print(f"torch {torch.__version__}, threads {args.threads}, {args.experiment} {args.overrides}, batch {args.batch}"
          f"{', compiled' if args.compile else ''}{', evaluation forward' if args.eval else ', train step'}; {args.rounds} rounds of {args.steps} timed steps a process")
    runs = {side: [] for side in SIDES}
    for r in range(args.rounds):
        for side in (SIDES if r % 2 == 0 else SIDES[::-1]):
            command = [sys.executable, __file__, "--child", side, "--experiment", args.experiment, "--batch", str(args.batch),
                       "--threads", str(args.threads), "--steps", str(args.steps), *(["--compile"] if args.compile else []),
                       *(["--eval"] if args.eval else []),
                       *args.overrides]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode != 0:
                raise SystemExit(f"the {side} process failed:\n{done.stderr[-3000:]}")
            run = json.loads(done.stdout.strip().splitlines()[-1])
            if run["side"] != side:
                raise SystemExit(f"asked for malloc={side}, the process ran {run['side']}")
            runs[side].append(run)
            print(f"round {r + 1} {side}: {', '.join(f'{t:.2f}' for t in run['times'])} s", flush=True)

    print("| malloc | step (median of the processes' medians) | minor page faults a step | system s a step | peak resident GiB |")
    print("| --- | ---: | ---: | ---: | ---: |")
    medians = {side: [statistics.median(run["times"]) for run in runs[side]] for side in SIDES}
    for side in SIDES:
        faults = statistics.median(f for run in runs[side] for f in run["faults"])
        system_s = statistics.median(s for run in runs[side] for s in run["system_s"])
        peak = max(run["peak_gib"] for run in runs[side])
        print(f"| {side} | {statistics.median(medians[side]):.3f} s | {faults:,.0f} | {system_s:.3f} | {peak:.2f} |")
    ratios = [k / s for s, k in zip(medians["system"], medians["keep"])]
    print(f"keep / system by round: {', '.join(f'{x:.3f}' for x in ratios)}; median {statistics.median(ratios):.3f}, "
          f"keep faster in {sum(x < 1 for x in ratios)} of {len(ratios)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
