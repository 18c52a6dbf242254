"""coxq-torchrl: COX-Q, off-policy safe RL, as TorchRL components linked by TensorDicts."""

__version__ = "0.1.0"
