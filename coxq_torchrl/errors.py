"""Errors that several layers raise alike (the losses, the collectors, the env transforms).

Kept apart from any one layer, so that each can raise them without importing another.
"""

from __future__ import annotations

from tensordict.utils import NestedKey

__all__ = ["missing_cost_error"]


def missing_cost_error(key: NestedKey, where: str) -> KeyError:
    """The error raised wherever a cost signal is expected but absent.

    A constrained agent that silently reads a missing cost as zero believes it is perfectly safe,
    so every component raises this instead of defaulting.

    Examples:
        >>> err = missing_cost_error("cost", "the batch")
        >>> isinstance(err, KeyError), err.args[0].split(".")[0]
        (True, "cost signal 'cost' not found in the batch")
    """
    return KeyError(
        f"cost signal {key!r} not found in {where}. COX-Q needs a per-step cost from the "
        f"environment and never treats a missing one as zero: emit it as an observation entry "
        f"(or an info entry read by coxq_torchrl.envs.CostInfoReader), or point `cost_key` at "
        f"the entry your environment uses."
    )
