"""Callbacks: example images for W&B."""

from __future__ import annotations

import lightning as L
import torch

from lara.data.batch import denormalise_image
from lara.training.metrics import IMAGE_KEY
from lara.visualise import example_image


class BevExampleImages(L.Callback):
    """Every `every_n_val` validations, log cameras + ground truth + prediction of the first val sample."""

    def __init__(self, cameras, every_n_val: int = 2):
        self.cameras = tuple(cameras)
        self.every_n_val = max(1, int(every_n_val))
        self._count = 0
        self._batch = None

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        if batch_idx == 0 and trainer.is_global_zero:
            self._batch = (batch, outputs)

    def on_validation_epoch_end(self, trainer, pl_module):
        if trainer.sanity_checking or self._batch is None or not trainer.is_global_zero:
            return
        self._count += 1
        if (self._count - 1) % self.every_n_val:
            return
        batch, logits = self._batch
        self._batch = None
        img = self.render(batch, logits)
        for logger in trainer.loggers:
            if hasattr(logger, "log_image"):
                logger.log_image(key=IMAGE_KEY, images=[img], step=trainer.global_step)

    def render(self, batch, logits: torch.Tensor):
        images = [denormalise_image(im.cpu()) for im in batch["images"][0]]
        prob = torch.sigmoid(logits[0, 0].float()).cpu().numpy()
        return example_image(images, self.cameras, batch["bev"][0, 0].cpu().numpy(), prob)
