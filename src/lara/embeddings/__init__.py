"""Geometric embeddings: camera-side inputs (input.py) and BEV queries (query.py)."""

from lara.embeddings.input import (
    INPUT_EMBEDDINGS,
    CameraIndexEmbedding,
    CompositeEmbedding,
    FourierEmbedding,
    PetrEmbedding,
    PluckerEmbedding,
    RayEmbedding,
)
from lara.embeddings.query import CoordsQuery, CoordsRadialQuery, FourierQuery, LearnedQuery

__all__ = [
    "INPUT_EMBEDDINGS",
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
