"""Evaluating trained models: a checkpoint on a split (checkpoint), under rig changes (rig), over a sweep (rig_transfer)."""
