"""Small utilities shared by scripts, trainers and tests."""

from coxq_torchrl.utils.malloc import retain_freed_memory
from coxq_torchrl.utils.seeding import seed_everything

__all__ = ["retain_freed_memory", "seed_everything"]
