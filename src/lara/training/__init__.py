"""Training: the LightningModule, metrics, callbacks, builders and the run entry points."""
