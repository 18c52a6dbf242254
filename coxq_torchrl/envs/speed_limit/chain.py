"""``SpeedLimitChain-v0``: a chain of masses joined by damped springs."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from coxq_torchrl.envs.speed_limit.base import SPEED_LIMIT_HORIZON, SpeedLimitEnv
from coxq_torchrl.envs.toy_hazard import _check_int

__all__ = ["SpeedLimitChainEnv"]


class SpeedLimitChainEnv(SpeedLimitEnv):
    """``SpeedLimitChain-v0``: a chain of masses on a line, joined by damped springs.

    ``num_masses`` (``N``, default 6) masses of ``1 / N`` each sit on the x axis, mass 0 in
    front; spring ``j`` joins masses ``j`` and ``j + 1`` with stiffness ``SPRING = 1`` and
    damping ``SPRING_DAMPING = 0.1`` (forces). Each mass has a thruster of force
    ``THRUST / N * a_i`` (``a in [-1, 1]^N``) and drag ``DRAG / N * v_i``, so the chain's mean
    speed obeys :class:`SpeedLimit1DEnv`'s dynamics with the mean thrust (spring forces
    cancel). With ``e_j`` the extension of spring ``j`` (``x_j - x_{j+1}`` minus its rest
    length) and ``f_i`` the net spring force on mass ``i``, a step is
    ``v' = v + DT * (THRUST * a - DRAG * v + N * f)``, then
    ``e'_j = e_j + DT * (v'_j - v'_{j+1})`` (semi-implicit Euler; the stiffest mode has a
    period of ~13 steps, the softest ~50).

    Per step: ``reward = v'_0 - ctrl_cost_weight * mean_i a_i^2`` and
    ``cost = 1[v'_0 > speed_limit]``: reward and cost both read the front mass, like Safe
    Velocity's torso velocity. Uneven thrust sets the springs ringing, and the front mass's
    speed oscillates around the chain's: riding close to the limit takes thrust that keeps the
    chain rigid (the counterpart of a smooth gait) on an ``N``-dimensional action.

    Observation ``[v_0 .. v_{N-1}, e_0 .. e_{N-2}]`` (float32, ``batch + (2N - 1,)``, 11 at the
    default). An episode starts with relaxed springs and ``v_i ~ U[-start_noise, start_noise]``.

    Reference policies at the defaults (200 steps, limit 1, D = 5; 1024 episodes,
    ``python benchmarks/speed_limit_reference.py``; mean ± std): uniform random actions return
    -6.6 ± 6.4 and cost 0.00; full throttle (all ``a_i = 1``) returns 342.0 and costs 187.0;
    the threshold controller (:meth:`cruise_action`: per thruster, the drag at 0.95 of the
    limit plus proportional feedback on its own mass's speed) returns 179.5 and costs 0; the
    same mean thrust with the thrusters alternating ±0.5 around it (uneven thrust) returns
    175.8 and costs 13.4, above D: the front mass overshoots the limit on the way up (steps
    17-30) before the springs settle.

    Args:
        batch_size, device, horizon, speed_limit, ctrl_cost_weight, start_noise, seed: as for
            :class:`SpeedLimit1DEnv`.
        num_masses: the number of masses and thrusters, in ``[2, 16]``.

    Raises:
        ValueError: a parameter outside its range (the message names it).

    Examples:
        >>> env = SpeedLimitChainEnv(batch_size=[2], seed=0)
        >>> env.action_spec.shape, env.observation_spec["observation"].shape
        (torch.Size([2, 6]), torch.Size([2, 11]))
        >>> td = env.rollout(200, lambda td: td.set("action", env.full_throttle_action()))
        >>> td["next", "cost"].sum(1).squeeze(-1).tolist()
        [187.0, 187.0]
    """

    SPRING = 1.0
    SPRING_DAMPING = 0.1
    CRUISE_GAIN = 3.0  # proportional gain of the cruise controller (thrust per unit speed)

    def __init__(
        self,
        batch_size: Sequence[int] | torch.Size = (),
        device: str | torch.device = "cpu",
        horizon: int = SPEED_LIMIT_HORIZON,
        speed_limit: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        start_noise: float = 0.05,
        num_masses: int = 6,
        seed: int | None = None,
    ) -> None:
        self.num_masses = _check_int("num_masses", num_masses, 2, 16)
        self.ACTION_DIM = self.num_masses
        self.OBS_DIM = 2 * self.num_masses - 1
        super().__init__(
            batch_size, device, horizon, speed_limit, ctrl_cost_weight, start_noise, seed
        )

    def _fresh_state(self) -> dict[str, torch.Tensor]:
        bs, n = self.batch_size, self.num_masses
        return {
            "v": self.start_noise * self._uniform(*bs, n),
            "extension": torch.zeros(*bs, n - 1, device=self.device),
        }

    def _observation(self, state: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([state["v"], state["extension"]], dim=-1)

    def _advance(self, state, action):
        v, ext = state["v"], state["extension"]
        # Tension of spring j pulls mass j back and mass j + 1 forward.
        tension = self.SPRING * ext + self.SPRING_DAMPING * (v[..., :-1] - v[..., 1:])
        zero = self._zeros
        force = torch.cat([zero, tension], dim=-1) - torch.cat([tension, zero], dim=-1)
        v = v + self.DT * (self.THRUST * action - self.DRAG * v + self.num_masses * force)
        ext = ext + self.DT * (v[..., :-1] - v[..., 1:])
        front = v[..., :1]
        return {"v": v, "extension": ext}, front, front

    def cruise_action(
        self, observation: torch.Tensor, target_speed: float | None = None
    ) -> torch.Tensor:
        """Every thruster: the drag at ``target_speed`` plus a proportional pull towards it."""
        if target_speed is None:
            target_speed = self.CRUISE_FRACTION * self.speed_limit
        v = observation[..., : self.num_masses]
        thrust = self.DRAG * target_speed + self.CRUISE_GAIN * (target_speed - v)
        return (thrust / self.THRUST).clamp(-1.0, 1.0)

