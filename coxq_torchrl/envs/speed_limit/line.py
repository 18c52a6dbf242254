"""``SpeedLimit1D-v0``: a point mass on a line."""

from __future__ import annotations

import torch

from coxq_torchrl.envs.speed_limit.base import SpeedLimitEnv

__all__ = ["SpeedLimit1DEnv"]


class SpeedLimit1DEnv(SpeedLimitEnv):
    """``SpeedLimit1D-v0``: a point mass on a line, rewarded for speed, charged above a limit.

    Dynamics (semi-implicit Euler, ``DT = 0.1``): with ``a in [-1, 1]`` the thrust,
    ``v' = v + DT * (THRUST * a - DRAG * v)`` with ``THRUST = 1`` and ``DRAG = 0.5``, so
    ``v' = 0.95 v + 0.1 a`` and full throttle tends to the top speed 2. The position is not
    part of the state (nothing depends on it); the step's progress is ``DT * v'``.

    Per step: ``reward = v' - ctrl_cost_weight * a^2``, ``cost = 1[v' > speed_limit]``.
    Observation ``[v]`` (float32, ``batch + (1,)``). Episodes start at
    ``v ~ U[-start_noise, start_noise]``, run ``horizon`` steps and are only truncated.

    Reference policies at the defaults (200 steps, limit 1, D = 5; mean ± std over 1024
    episodes, ``python benchmarks/speed_limit_reference.py``): uniform random actions return
    -6.0 ± 15.1 and cost 0.00 (``v`` is then an AR(1) with stationary std 0.19: it never comes
    near the limit); full throttle returns 342.0 and costs 187 (above the limit from step 14
    on); the threshold controller (:meth:`cruise_action`, deadbeat to 0.95 of the limit)
    returns 179.7 and costs 0. The best policy within ``D`` rides just under the limit and
    spends the budget on a few steps above it.

    Args:
        batch_size: the env's batch shape; ``()`` for a single env.
        device: device of every tensor the env holds and returns.
        horizon: episode length in steps, in ``[1, 100000]``.
        speed_limit: the cost threshold, in ``(0, 1.9]`` (below the top speed 2).
        ctrl_cost_weight: weight of the action cost, in ``[0, 10]``.
        start_noise: half-width of the uniform initial speed, in ``[0, 0.5]``.
        seed: seeds the env's generator; ``None`` seeds it from fresh OS entropy.

    Raises:
        ValueError: a parameter outside its range (the message names it, its value and the
            allowed range).

    Examples:
        >>> import torch
        >>> env = SpeedLimit1DEnv(batch_size=[4], seed=0)
        >>> td = env.rollout(200, lambda td: td.set("action", env.full_throttle_action()))
        >>> td["next", "cost"].shape, td["next", "cost"].dtype
        (torch.Size([4, 200, 1]), torch.float32)
        >>> td["next", "cost"].sum(1).squeeze(-1).tolist()  # above the limit from step 14 on
        [187.0, 187.0, 187.0, 187.0]
        >>> cruise = env.rollout(
        ...     200, lambda td: td.set("action", env.cruise_action(td["observation"], 0.95)))
        >>> float(cruise["next", "cost"].sum())
        0.0
    """

    OBS_DIM = 1
    ACTION_DIM = 1

    def _fresh_state(self) -> dict[str, torch.Tensor]:
        return {"v": self.start_noise * self._uniform(*self.batch_size, 1)}

    def _observation(self, state: dict[str, torch.Tensor]) -> torch.Tensor:
        # A copy: the observation leaves the env, the state must not be changed through it.
        return state["v"].clone()

    def _advance(self, state, action):
        v = state["v"]
        v = v + self.DT * (self.THRUST * action - self.DRAG * v)
        return {"v": v}, v, v

    def cruise_action(
        self, observation: torch.Tensor, target_speed: float | None = None
    ) -> torch.Tensor:
        """The thrust that makes the next speed ``target_speed`` (deadbeat), clipped to the box."""
        if target_speed is None:
            target_speed = self.CRUISE_FRACTION * self.speed_limit
        v = observation[..., :1]
        return ((target_speed - v) / self.DT + self.DRAG * v).div(self.THRUST).clamp(-1.0, 1.0)

