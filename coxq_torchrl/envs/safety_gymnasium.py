"""Adapter for TorchRL's own ``SafetyGymnasiumEnv`` / ``SafetyGymnasiumWrapper``."""

from __future__ import annotations

from torchrl.envs import EnvBase, TransformedEnv

from coxq_torchrl.envs.make import safe_env_transforms

__all__ = ["adapt_safety_gymnasium"]


def adapt_safety_gymnasium(env: EnvBase) -> TransformedEnv:
    """Give a TorchRL Safety-Gymnasium env the same keys, shapes and dtypes as ``make_env``.

    TorchRL's ``SafetyGymnasiumEnv`` writes the cost as a float64 scalar ``"cost"`` observation
    (no trailing dim) and leaves observations float64. Appending :func:`safe_env_transforms`
    makes it float32 and reward-shaped and adds step count and episode sums, so everything
    downstream treats it like a task of :func:`~coxq_torchrl.envs.make_env`. Batched envs
    (``SerialEnv``/``ParallelEnv`` of Safety-Gymnasium envs) work the same way.

    Args:
        env: a TorchRL env that declares a ``"cost"`` observation entry (``KeyError`` if not).

    Examples:
        >>> from torchrl.envs.libs.safety_gymnasium import SafetyGymnasiumEnv
        >>> base = SafetyGymnasiumEnv("SafetyPointGoal1-v0")  # doctest: +SKIP
        >>> env = adapt_safety_gymnasium(base)  # doctest: +SKIP
        >>> env.rollout(3)["next", "cost"].dtype  # doctest: +SKIP
        torch.float32
    """
    if not isinstance(env, EnvBase):
        raise TypeError(
            f"adapt_safety_gymnasium expects a TorchRL EnvBase (e.g. SafetyGymnasiumEnv), "
            f"got {type(env).__name__}."
        )
    return TransformedEnv(env, safe_env_transforms())
