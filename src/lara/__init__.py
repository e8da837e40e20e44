"""LaRa lab: Latents and Rays for multi-camera BEV segmentation."""

__version__ = "0.1.0"
