"""Data: the batch contract, BEV rasterisation, SimScenes and nuScenes."""
