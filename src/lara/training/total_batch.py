"""The total batch of a run: per-device batch x devices x nodes x accumulate_grad_batches.

`data.total_batch` (null = not enforced) states the batch an optimizer step averages over, as
the paper states 8 (4 GPUs x 2). The run reaches it on whatever devices it gets by accumulating
gradients; a total it cannot reach exactly is refused before training.
"""

from __future__ import annotations

import torch


def count_devices(devices, accelerator: str) -> int:
    """Devices per node as Lightning resolves `trainer.devices` (an int is taken as given)."""
    if isinstance(devices, (list, tuple)):
        return len(devices)
    if isinstance(devices, str) and devices != "auto":
        devices = devices.strip()
        if "," in devices:
            return len([d for d in devices.split(",") if d.strip()])
        devices = int(devices)
    gpu = accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available())
    if devices == "auto":
        return torch.cuda.device_count() if gpu else 1  # Lightning: every GPU, or one CPU process
    if devices == -1:
        if not gpu:
            raise ValueError(f"trainer.devices=-1 means every GPU, but trainer.accelerator={accelerator!r} has none")
        return torch.cuda.device_count()
    return int(devices)


def accumulation(total_batch, batch_size: int, devices: int, num_nodes: int = 1) -> int:
    """accumulate_grad_batches reaching `total_batch` exactly (1 when total_batch is None)."""
    if total_batch is None:
        return 1
    per_step = int(batch_size) * int(devices) * int(num_nodes)
    if per_step <= 0 or int(total_batch) % per_step:
        raise ValueError(
            f"data.total_batch={total_batch} cannot be reached: data.batch_size={batch_size} x "
            f"{devices} devices x {num_nodes} nodes = {per_step} per step does not divide it; "
            f"change trainer.devices, data.batch_size or data.total_batch"
        )
    return int(total_batch) // per_step


def accumulate_grad_batches(cfg) -> int | None:
    """trainer.accumulate_grad_batches reaching cfg.data.total_batch; None when it is not enforced."""
    total = cfg.data.get("total_batch")
    if total is None:
        return None
    t = cfg.trainer
    devices = count_devices(t.get("devices", "auto"), t.get("accelerator", "auto"))
    return accumulation(total, cfg.data.batch_size, devices, t.get("num_nodes") or 1)


# The official code trains 4 GPUs x 2 samples with SyncBatchNorm (its configs/trainer/ddp.yaml):
# every batch-norm layer normalises over 8 samples (8 x 6 camera images in the image encoder).
OFFICIAL_BATCHNORM_SAMPLES = 8


def log_total_batch(trainer, batch_size: int, sync_batchnorm: bool, log) -> tuple[int, int]:
    """Log and return (the total batch the Trainer steps on, the samples a batch-norm layer normalises over).

    Accumulated batches reach the total batch for the gradient, not for batch norm: each forward
    normalises over its own batch, or over every device's when SyncBatchNorm is on (trainer.sync_batchnorm).
    """
    total = int(batch_size) * trainer.world_size * trainer.accumulate_grad_batches
    log.info("total batch %d = %d per device x %d devices x %d nodes x %d accumulated batches", total, batch_size,
             trainer.num_devices, trainer.num_nodes, trainer.accumulate_grad_batches)
    synced = sync_batchnorm and trainer.world_size > 1  # Lightning applies SyncBatchNorm under DDP only
    batchnorm = int(batch_size) * (trainer.world_size if synced else 1)
    log.info("batch norm normalises over %d samples per forward (%s; official code: %d, 4 GPUs x 2 synchronised)",
             batchnorm, f"synchronised over {trainer.world_size} devices" if synced else "one device's batch",
             OFFICIAL_BATCHNORM_SAMPLES)
    return total, batchnorm
