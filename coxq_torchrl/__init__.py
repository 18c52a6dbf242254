"""coxq-torchrl: COX-Q, off-policy safe RL, as TorchRL components linked by TensorDicts."""

__version__ = "0.1.0"

__all__ = ["load_policy"]


def __getattr__(name: str):
    # Lazy, so that `import coxq_torchrl` stays light (no env or trainer import).
    if name == "load_policy":
        from coxq_torchrl.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'coxq_torchrl' has no attribute {name!r}")
