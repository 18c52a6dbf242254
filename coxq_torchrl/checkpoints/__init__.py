"""Checkpoints on disk: atomic, verified directories (:mod:`~coxq_torchrl.checkpoints.store`)
holding tensors and plain data only (:mod:`~coxq_torchrl.checkpoints.plain_state`), so they
load with ``torch.load(..., weights_only=True)``."""
