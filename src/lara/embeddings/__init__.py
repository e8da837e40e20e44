"""Geometric embeddings: camera-side inputs (input.py) and BEV queries (query.py)."""

from lara.embeddings.input import (
    CameraIndexEmbedding,
    CompositeEmbedding,
    FourierEmbedding,
    PetrEmbedding,
    PluckerEmbedding,
    RayEmbedding,
)
from lara.embeddings.query import CoordsQuery, CoordsRadialQuery, FourierQuery, LearnedQuery

__all__ = [
    "CameraIndexEmbedding",
    "CompositeEmbedding",
    "CoordsQuery",
    "CoordsRadialQuery",
    "FourierEmbedding",
    "FourierQuery",
    "LearnedQuery",
    "PetrEmbedding",
    "PluckerEmbedding",
    "RayEmbedding",
]
