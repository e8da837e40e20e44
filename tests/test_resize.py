"""Bilinear resizes stay eager under torch.compile (lara.model.resize): inductor's CPU backward of
its own bilinear lowering was measured 3-6x slower than ATen's kernel."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lara.model.resize import bilinear_resize


def test_bilinear_resize_is_f_interpolate_in_values_and_gradient():
    for align_corners in (True, False):
        x = torch.randn(2, 3, 5, 7, requires_grad=True)
        y = bilinear_resize(x, (9, 13), align_corners=align_corners)
        expected = F.interpolate(x, size=(9, 13), mode="bilinear", align_corners=align_corners)
        assert torch.equal(y, expected)
        weights = torch.randn_like(y)
        (grad,) = torch.autograd.grad((y * weights).sum(), x)
        (expected_grad,) = torch.autograd.grad((expected * weights).sum(), x)
        assert torch.equal(grad, expected_grad)


def traced_calls(model: nn.Module, *inputs) -> list[str]:
    """The names of the functions torch.compile's graphs call when `model` runs compiled (a recording
    backend: dynamo's graphs, run as they are)."""
    names = []

    def record(graph_module, example_inputs):
        names.extend(str(node.target) for node in graph_module.graph.nodes if node.op == "call_function")
        return graph_module.forward

    torch._dynamo.reset()
    torch.compile(model, backend=record)(*inputs)
    torch._dynamo.reset()
    return names


def test_the_compiled_lara_graphs_leave_every_bilinear_resize_to_the_eager_kernel():
    """experiment=tiny (its encoder fuses a resized stride-16 map, its BEV CNN resizes twice): none of
    the compiled graphs holds an interpolate, which a plain F.interpolate would put there (the control)."""
    from helpers import compose
    from lara.training.fit import build

    dm, module = build(compose(["experiment=tiny"]), {})
    cameras, (h, w) = dm.num_cameras, dm.image_size
    intrinsics = torch.tensor([[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]]).expand(1, cameras, 3, 3)
    calls = traced_calls(module.model.train(), torch.rand(1, cameras, 3, h, w), intrinsics, torch.eye(4).expand(1, cameras, 4, 4))
    assert any("conv2d" in c for c in calls) and any("scaled_dot_product_attention" in c for c in calls)  # the model was traced
    assert not [c for c in calls if "interpolate" in c or "upsample" in c]

    class PlainResize(nn.Module):
        def forward(self, x):
            return F.interpolate(x * 2, size=(6, 6), mode="bilinear", align_corners=True)

    assert any("interpolate" in c for c in traced_calls(PlainResize(), torch.randn(1, 2, 3, 3)))
