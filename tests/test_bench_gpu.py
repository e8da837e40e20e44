"""benchmarks/bench_gpu.py's CPU path on the tiny config: the script a CUDA machine runs gives a row
of samples/s for every precision and mode, for every model (nothing asserted on the times)."""

import importlib.util
import re

import pytest
import torch

from helpers.config import CONF

SCRIPT = CONF.parent / "benchmarks" / "bench_gpu.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_gpu", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(out: str) -> list[tuple[str, str, int, float]]:
    rows = re.findall(r"^\| (\w+) \| (\w+) \| (\d+) \| ([\d.]+) \| [\d.]+ \|$", out, flags=re.M)
    return [(p, m, int(b), float(r)) for p, m, b, r in rows]


@pytest.fixture
def one_thread():
    """torch 2.14.1's oneDNN bf16 convolution weight-gradient corrupts the heap with 2 threads on an
    AVX512-BF16 CPU (AMD EPYC, 2026-12-24: SIGSEGV / SIGABRT in mkldnn_convolution_backward_weights,
    6 of 6 runs of the tiny bf16 step; 5 of 5 pass on 1 thread). The test is of the script, not of
    that kernel: one thread, the count restored after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("model", ["lara", "lift_splat", "cvt", "simple_bev"])
def test_every_precision_gives_a_rate_for_every_model_on_the_cpu_path(model, capsys, one_thread):
    assert _bench().main(["--device", "cpu", "--experiment", "tiny", "--batches", "1", "--steps", "1",
                          "--modes", "eager", f"model={model}"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert [(p, m, b) for p, m, b, _ in rows] == [("fp32", "eager", 1), ("tf32", "eager", 1), ("bf16", "eager", 1)]
    assert all(rate > 0 for *_, rate in rows)


@pytest.mark.slow
def test_compile_gives_a_rate_on_the_cpu_path(capsys):
    """torch.compile of the whole train step, backward included; tiny's fused encoder repeats the last
    row and column of its stride-16 map (image_encoder.upsample_stride16), as the paper's 224 x 480 does."""
    assert _bench().main(["--device", "cpu", "--experiment", "tiny", "--batches", "1", "--steps", "1",
                          "--modes", "compile", "--precisions", "fp32"]) == 0
    assert [(p, m) for p, m, *_ in _rows(capsys.readouterr().out)] == [("fp32", "compile")]


def test_a_missing_cuda_device_is_said_in_one_line(capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device: the refusal is for machines without one")
    with pytest.raises(SystemExit):
        _bench().main(["--experiment", "tiny"])
    assert "--device cuda but torch sees no CUDA device" in capsys.readouterr().err


def test_the_step_profile_names_each_module_its_flops_and_the_matmul_bound(capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))  # profile_step imports bench_gpu beside it
    spec = importlib.util.spec_from_file_location("profile_step", SCRIPT.parent / "profile_step.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--experiment", "tiny", "--threads", "1", "--steps", "1", "--ops", "5"]) == 0
    out = capsys.readouterr().out
    assert "one step's top 5 operators by self time" in out and "aten::" in out
    assert re.search(r"^matmul 2048\^3 fp32: [\d.]+ GFLOP/s before the steps, [\d.]+ after \(the bound takes the higher\)$", out, flags=re.M)
    for name in ("encoder", "encoder_block", "self_blocks", "decoder_block", "bev_cnn", "optimiser"):
        assert re.search(rf"^\| {name}\b", out, flags=re.M), name
    flops = float(re.search(r"FLOPs ([\d.]+) G", out).group(1))
    assert flops > 0 and re.search(r"^step / \(FLOPs at the matmul rate\) = .* = [\d.]+x$", out, flags=re.M)


def test_the_profile_counts_a_depthwise_convolutions_backward_as_its_forward_twice(monkeypatch):
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("profile_step", SCRIPT.parent / "profile_step.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    conv = torch.nn.Conv2d(64, 64, 3, padding=1, groups=64)
    x = torch.randn(1, 64, 32, 32, requires_grad=True)
    with FlopCounterMode(display=False, custom_mapping=module.FLOP_FORMULAS) as counter:
        conv(x).sum().backward()
    forward = 2 * 64 * 32 * 32 * 9  # every output element: C_in / groups = 1 channel x 3 x 3
    assert counter.get_total_flops() == 3 * forward  # forward + grad_input + grad_weight


def test_the_profile_counts_the_cpu_attention_as_its_products(monkeypatch):
    import torch
    import torch.nn.functional as F
    from torch.utils.flop_counter import FlopCounterMode

    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("profile_step", SCRIPT.parent / "profile_step.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    b, h, s_q, s_k, d = 1, 4, 32, 96, 8
    q = torch.randn(b, h, s_q, d, requires_grad=True)
    k, v = torch.randn(b, h, s_k, d, requires_grad=True), torch.randn(b, h, s_k, d, requires_grad=True)
    product = 2 * b * h * s_q * s_k * d  # one of q @ k^T, scores @ v and the backward's products
    with FlopCounterMode(display=False, custom_mapping=module.FLOP_FORMULAS) as counter:
        out = F.scaled_dot_product_attention(q, k, v)
    assert counter.get_total_flops() == 2 * product  # the forward: as the explicit attention's two bmm
    with FlopCounterMode(display=False, custom_mapping=module.FLOP_FORMULAS) as counter:
        out.sum().backward()
    assert counter.get_total_flops() == 5 * product  # the scores recomputed, then four gradients


@pytest.mark.slow
def test_the_compiled_step_profile_names_its_operators_and_the_bound(capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("profile_step", SCRIPT.parent / "profile_step.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--experiment", "tiny", "--threads", "1", "--steps", "1", "--compile"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^train step \(compiled\): [\d.]+ s", out, flags=re.M) and "CompiledFxGraph" in out
    assert re.search(r"^step / \(FLOPs at the matmul rate\) = .* = [\d.]+x$", out, flags=re.M)
