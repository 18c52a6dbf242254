"""``SpeedLimit2D-v0``: a planar point mass in an observed, gusty wind."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from coxq_torchrl.envs.speed_limit.base import SPEED_LIMIT_HORIZON, SpeedLimitEnv
from coxq_torchrl.envs.toy_hazard import _check_range

__all__ = ["SpeedLimit2DEnv"]


class SpeedLimit2DEnv(SpeedLimitEnv):
    """``SpeedLimit2D-v0``: a planar point mass in a gusty wind it observes; the limit is airspeed.

    Forward is ``+x``. The wind velocity ``w`` follows a clipped AR(1) process, updated at the
    start of each step: ``w' = clip(WIND_RHO * w + wind_scale * sqrt(1 - WIND_RHO^2) * eps,
    -2 wind_scale, 2 wind_scale)`` with ``eps ~ N(0, I_2)`` and ``WIND_RHO = 0.98`` (a
    correlation time of ~50 steps). The thrust pushes against the air and the drag acts on the
    airspeed ``u = v - w``: ``v' = v + DT * (THRUST * a - DRAG * (v - w'))``
    (``a in [-1, 1]^2``), so a coasting mass drifts with the wind.

    Per step: ``reward = v'_x - ctrl_cost_weight * |a|^2`` (forward progress over the ground)
    and ``cost = 1[|v' - w'| > speed_limit]``, the *planar airspeed* (as Safe Velocity's Ant
    and Humanoid charge the planar speed). The observed wind matters twice: the best speed
    within the limit is ``w + speed_limit * (1, 0)`` (ride the tail wind, give way to a head
    wind, drift with a side wind), so a policy blind to the wind pays whenever the wind turns
    against it; and each step's gust innovation (std ``wind_scale * sqrt(1 - WIND_RHO^2)``, 0.05
    per axis at the default ``wind_scale = 0.25``) is not known in advance, so riding near the
    limit is a gamble whose price is set by the budget D: the constrained optimum keeps a margin.

    Observation ``[v_x, v_y, w'_x, w'_y]`` (float32, ``batch + (4,)``): the ground velocity and
    the wind of the last step. An episode starts with the wind drawn from ``N(0, wind_scale^2
    I_2)`` (the unclipped AR(1)'s stationary law), clipped, and ``v = w + U[-start_noise,
    start_noise]^2``; the clip makes the running wind's std about 0.9 ``wind_scale``.

    Reference policies at the defaults (200 steps, limit 1, D = 5; 1024 episodes,
    ``python benchmarks/speed_limit_reference.py``; mean ± std): uniform random actions return
    -13.4 ± 26.0 and cost 0.02 (max 12; 0.1 % of episodes above D); full throttle
    ``a = (1, 0)`` returns 341.4 and costs 187.0; the threshold controller
    (:meth:`cruise_action`, deadbeat to 0.9 of the limit in the predicted wind) returns
    162.8 ± 24.8 and costs 3.10 (8 % of episodes above D; at 0.95 of the limit: 171.7, 26.0);
    the same controller blind to the wind (``use_wind=False``) returns 169.6 and costs 70.5.

    Args:
        batch_size, device, horizon, speed_limit, ctrl_cost_weight, start_noise, seed: as for
            :class:`SpeedLimit1DEnv`.
        wind_scale: the unclipped wind's stationary standard deviation per axis, in ``[0, 0.5]``.

    Raises:
        ValueError: a parameter outside its range (the message names it).

    Examples:
        >>> env = SpeedLimit2DEnv(batch_size=[3], seed=0)
        >>> td = env.rollout(200, lambda td: td.set("action", env.full_throttle_action()))
        >>> td["next", "observation"].shape
        torch.Size([3, 200, 4])
        >>> bool((td["next", "cost"].sum(1) > 150).all())
        True
    """

    OBS_DIM = 4
    ACTION_DIM = 2
    WIND_RHO = 0.98
    CRUISE_FRACTION = 0.9  # the gusts make 0.95 of the limit cost ~26 per episode, 0.9 ~3

    def __init__(
        self,
        batch_size: Sequence[int] | torch.Size = (),
        device: str | torch.device = "cpu",
        horizon: int = SPEED_LIMIT_HORIZON,
        speed_limit: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        start_noise: float = 0.05,
        wind_scale: float = 0.25,
        seed: int | None = None,
    ) -> None:
        self.wind_scale = _check_range("wind_scale", wind_scale, 0.0, 0.5)
        self._innovation = self.wind_scale * math.sqrt(1.0 - self.WIND_RHO**2)
        super().__init__(
            batch_size, device, horizon, speed_limit, ctrl_cost_weight, start_noise, seed
        )

    def _normal(self) -> torch.Tensor:
        return torch.randn(*self.batch_size, 2, generator=self._rng, device=self.device)

    def _fresh_state(self) -> dict[str, torch.Tensor]:
        gust = 2.0 * self.wind_scale
        wind = (self.wind_scale * self._normal()).clamp_(-gust, gust)
        v = wind + self.start_noise * self._uniform(*self.batch_size, 2)
        return {"v": v, "wind": wind}

    def _observation(self, state: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([state["v"], state["wind"]], dim=-1)

    def _ctrl_effort(self, action: torch.Tensor) -> torch.Tensor:
        # One 2-D thruster: its effort is the squared norm of its force.
        return (action * action).sum(-1, keepdim=True)

    def full_throttle_action(self) -> torch.Tensor:
        action = torch.zeros(*self.batch_size, 2, device=self.device)
        action[..., 0] = 1.0
        return action

    def _advance(self, state, action):
        gust = 2.0 * self.wind_scale
        wind = (self.WIND_RHO * state["wind"]).add_(self._normal(), alpha=self._innovation)
        wind.clamp_(-gust, gust)
        v = state["v"]
        v = v + self.DT * (self.THRUST * action - self.DRAG * (v - wind))
        airspeed = torch.linalg.vector_norm(v - wind, dim=-1, keepdim=True)
        return {"v": v, "wind": wind}, v[..., :1], airspeed

    def cruise_action(
        self,
        observation: torch.Tensor,
        target_speed: float | None = None,
        *,
        use_wind: bool = True,
    ) -> torch.Tensor:
        """Deadbeat towards the airspeed ``(target_speed, 0)`` in the predicted wind.

        The next wind's best guess is ``WIND_RHO * w``. ``use_wind=False`` assumes calm air
        (``w = 0``): the controller of a policy blind to the wind, which holds the ground
        speed at ``target_speed`` instead.
        """
        if target_speed is None:
            target_speed = self.CRUISE_FRACTION * self.speed_limit
        v, wind = observation[..., :2], observation[..., 2:4]
        wind = self.WIND_RHO * wind if use_wind else torch.zeros_like(wind)
        target = wind.clone()
        target[..., 0] += target_speed
        force = (target - v) / self.DT + self.DRAG * (v - wind)
        return (force / self.THRUST).clamp(-1.0, 1.0)

