"""BEV query embeddings: one raw feature vector per BEV cell, before MLP_bev.

    q = SomeQuery(grid_shape=(X, Y), **options)
    q() -> [X * Y, q.out_dim], row-major: index i * Y + j is cell (i, j), i along x, j along y.
"""

from __future__ import annotations

import torch
from torch import nn

from lara.embeddings.input import fourier_features


def check_grid_shape(grid_shape) -> tuple[int, int]:
    shape = tuple(int(v) for v in grid_shape)
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"query grid_shape must be (X, Y) with positive sizes, got {tuple(grid_shape)}")
    return shape


def normalised_coords(grid_shape) -> torch.Tensor:
    """Paper eq. 3: Q_coords[i, j] = (2i / (X - 1) - 1, 2j / (Y - 1) - 1) -> [X, Y, 2]."""
    x, y = grid_shape
    gx, gy = torch.meshgrid(torch.linspace(-1.0, 1.0, x), torch.linspace(-1.0, 1.0, y), indexing="ij")
    return torch.stack([gx, gy], dim=-1)


class QueryEmbedding(nn.Module):
    """The interface of every BEV query embedding: built for a query grid of `grid_shape` (X, Y),
    q() -> [X * Y, out_dim] (the module docstring's layout)."""

    def __init__(self, grid_shape, out_dim: int):
        super().__init__()
        self.grid_shape = check_grid_shape(grid_shape)
        self.out_dim = int(out_dim)

    def forward(self) -> torch.Tensor:
        raise NotImplementedError(f"{type(self).__name__} must implement forward()")


class _FixedQuery(QueryEmbedding):
    """A query that is a constant table, kept as a buffer (moves with .to(), not saved)."""

    def __init__(self, grid_shape, table: torch.Tensor):
        super().__init__(grid_shape, table.shape[-1])
        self.register_buffer("table", table.reshape(-1, self.out_dim), persistent=False)

    def forward(self) -> torch.Tensor:
        return self.table


class CoordsQuery(_FixedQuery):
    """Normalised BEV coordinates (2 ch)."""

    def __init__(self, grid_shape):
        super().__init__(grid_shape, normalised_coords(check_grid_shape(grid_shape)))


class CoordsRadialQuery(_FixedQuery):
    """Normalised coordinates plus the radial distance of eq. 4, sqrt(x^2 + y^2) (3 ch)."""

    def __init__(self, grid_shape):
        coords = normalised_coords(check_grid_shape(grid_shape))
        radial = coords.norm(dim=-1, keepdim=True)
        super().__init__(grid_shape, torch.cat([coords, radial], dim=-1))


class FourierQuery(_FixedQuery):
    """fourier(x) (+) fourier(y) of the normalised coordinates: 2 * (1 + 2K) ch (66 for K = 16).

    Each axis uses its own coordinate and, by default, its own Nyquist frequency (size / 2);
    the axes are not swapped (the official version transposed them, wrong on non-square grids).
    """

    def __init__(self, grid_shape, num_bands: int = 16, max_freq: float | None = None):
        shape = check_grid_shape(grid_shape)
        coords = normalised_coords(shape)
        parts = [
            fourier_features(coords[..., axis], num_bands, shape[axis] / 2.0 if max_freq is None else max_freq)
            for axis in (0, 1)
        ]
        super().__init__(grid_shape, torch.cat(parts, dim=-1))


class LearnedQuery(QueryEmbedding):
    """X * Y x dim free parameters (dim = 32 in the paper's supplementary).

    Initialised N(0, init_std): std 1 as the official code (torch.randn).
    """

    def __init__(self, grid_shape, dim: int = 32, init_std: float = 1.0):
        super().__init__(grid_shape, dim)
        self.table = nn.Parameter(torch.randn(self.grid_shape[0] * self.grid_shape[1], dim) * init_std)

    def forward(self) -> torch.Tensor:
        return self.table
