"""SimScenes: procedural 6-camera street scenes with exact BEV labels (the embedded default dataset).

    from lara.data.simscenes import SimScenes, SimScenesDataModule

Modules: rig (camera rigs), objects (classes and sizes), scene (scene description), layout
(random worlds), renderer (OpenCV rasteriser), labels (visibility tokens, BEV labels), dataset,
datamodule, export (nuScenes-format dataroot), mosaic (the picture of a sample).
"""

from lara.data.simscenes.dataset import SimScenes

__all__ = ["SimScenes", "SimScenesDataModule"]


def __getattr__(name):
    # The datamodule pulls in Lightning; import it only when asked for.
    if name == "SimScenesDataModule":
        from lara.data.simscenes.datamodule import SimScenesDataModule

        return SimScenesDataModule
    raise AttributeError(name)
