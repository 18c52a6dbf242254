"""Small utilities shared by scripts, trainers and tests."""

from coxq_torchrl.utils.seeding import seed_everything

__all__ = ["seed_everything"]
