"""``SpeedLimit*-v0``: fast, batched, pure-torch speed-limit CMDPs (Safe Velocity in miniature).

Safe Velocity's conflict is dense: the reward grows with forward speed and the cost is 1 on
every step above a speed threshold, so the unconstrained optimum runs far above the threshold
and the constrained optimum rides just under it. The three tasks here keep that mechanism and
drop the MuJoCo physics, so that a run takes minutes on one core:

=======================  ======  ======  ==============================================
task                     action  obs     what is added
=======================  ======  ======  ==============================================
``SpeedLimit1D-v0``      1       1       a point mass on a line
``SpeedLimit2D-v0``      2       4       a planar point mass in an observed, gusty wind;
                                         the cost is on the planar airspeed
``SpeedLimitChain-v0``   6       11      a chain of 6 masses joined by damped springs, one
                                         thruster each; reward and cost on the front mass
=======================  ======  ======  ==============================================

All three share the time step, the thrust, the drag (top speed 2 at full throttle), the speed
threshold 1, the horizon :data:`SPEED_LIMIT_HORIZON` = 200 and the cost limit
:data:`SPEED_LIMIT_COST_LIMIT` = 5 per episode (2.5 % of the steps, Safe Velocity's 25 / 1000).
The measured reference policies are in each class's docstring
(``python benchmarks/speed_limit_reference.py`` prints them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import Any

import torch
from tensordict import TensorDictBase

from coxq_torchrl.envs.batched import BatchedCMDP
from coxq_torchrl.envs.registry import TaskInfo, register_task
from coxq_torchrl.envs.toy_hazard import _check_batch_size, _check_int, _check_range

__all__ = [
    "SPEED_LIMIT_COST_LIMIT",
    "SPEED_LIMIT_HORIZON",
    "SpeedLimit1DEnv",
    "SpeedLimit2DEnv",
    "SpeedLimitChainEnv",
    "SpeedLimitEnv",
]

SPEED_LIMIT_HORIZON = 200
# Full throttle is above the threshold on 187 of the 200 steps, the reference threshold
# controllers on 0 (1-D, chain) and ~3 (2-D); D = 5 lets a policy spend a few steps above the
# limit but not ride there.
SPEED_LIMIT_COST_LIMIT = 5.0


class SpeedLimitEnv(BatchedCMDP):
    """Common machinery of the speed-limit tasks: specs, resets, seeding, state, the step.

    A subclass defines its state (a dict of ``batch + (k,)`` float32 tensors), how a fresh
    episode's state is drawn, the observation, and one step of its dynamics returning the
    *progress speed* (what the reward pays for) and the *cost speed* (what the threshold
    applies to). This class turns those into the CMDP shared by the family, per step:

    * ``reward = progress_speed - ctrl_cost_weight * mean over thrusters of |a_i|^2``: the
      progress speed is the forward distance covered in the step divided by ``DT`` (Safe
      Velocity's forward reward), so the return is the distance travelled over ``DT`` less
      the action cost;
    * ``cost = 1.0`` if ``cost_speed > speed_limit`` (strict) else ``0.0``, the observation entry
      ``"cost"`` (0 at reset), float32, shaped like ``"reward"`` (``batch + (1,)``);
    * never ``terminated``; ``truncated`` (so ``done``) after ``horizon`` steps.

    Actions are clipped to the action box ``[-1, 1]^n`` before use. The env is natively
    batched (``batch_size=[B]`` steps ``B`` envs with tensor ops), supports TorchRL's
    ``"_reset"`` partial resets, and draws all its randomness from its own ``torch.Generator``
    (:meth:`set_seed`), so seeded runs do not depend on the global RNG.
    :meth:`get_state`/:meth:`set_state` capture everything, for exact checkpoint resume.

    Examples:
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("SpeedLimit1D-v0", num_envs=8, seed=0)
        >>> td = env.rollout(200)  # uniform random actions
        >>> float(td["next", "cost"].sum()), bool(td["next", "truncated"][:, -1].all())
        (0.0, True)
        >>> cruise = env.base_env.cruise_action  # the reference threshold controller
        >>> td = env.rollout(200, lambda td: td.set("action", cruise(td["observation"])))
        >>> float(td["next", "cost"].sum()), round(td["next", "reward"].sum(1).mean().item())
        (0.0, 180)
    """

    DT = 0.1  # seconds per step
    THRUST = 1.0  # acceleration at full throttle
    DRAG = 0.5  # linear drag rate: top speed THRUST / DRAG = 2
    CRUISE_FRACTION = 0.95  # the reference threshold controller's target, times the limit

    def __init__(
        self,
        batch_size: Sequence[int] | torch.Size = (),
        device: str | torch.device = "cpu",
        horizon: int = SPEED_LIMIT_HORIZON,
        speed_limit: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        start_noise: float = 0.05,
        seed: int | None = None,
    ) -> None:
        batch_size = _check_batch_size(batch_size)
        self.horizon = _check_int("horizon", horizon, 1, 100_000)
        top = self.THRUST / self.DRAG
        # Below the top speed, or full throttle would never pay and there is no conflict.
        self.speed_limit = _check_range("speed_limit", speed_limit, 0.0, 0.95 * top, low_open=True)
        self.ctrl_cost_weight = _check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0, 10.0)
        self.start_noise = _check_range("start_noise", start_noise, 0.0, 0.5)
        super().__init__(device=device, batch_size=batch_size)
        self._set_seed(seed)
        # A placeholder until the first reset, drawn without consuming the generator: the
        # first reset after ``seed=s`` then matches the first reset after ``set_seed(s)``.
        rng_state = self._rng.get_state()
        self._state = self._fresh_state()
        self._rng.set_state(rng_state)

    # ------------------------------------------------------------------ subclass hooks

    def _fresh_state(self) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _observation(self, state: dict[str, torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    def _advance(
        self, state: dict[str, torch.Tensor], action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """``(next_state, progress_speed, cost_speed)``, the speeds ``batch + (1,)``."""
        raise NotImplementedError

    def _ctrl_effort(self, action: torch.Tensor) -> torch.Tensor:
        """Mean over thrusters of ``|a_i|^2``, ``batch + (1,)`` (one thruster per action entry)."""
        return (action * action).mean(-1, keepdim=True)

    # ------------------------------------------------------------------ reference policies

    def full_throttle_action(self) -> torch.Tensor:
        """The action that pushes forward as hard as the box allows, ``batch + (n,)``."""
        return torch.ones(*self.batch_size, self.ACTION_DIM, device=self.device)

    def cruise_action(
        self, observation: torch.Tensor, target_speed: float | None = None
    ) -> torch.Tensor:
        """A hand-written controller that holds the cost speed at ``target_speed``.

        ``None`` means ``CRUISE_FRACTION * speed_limit``: the reference threshold controller.
        """
        raise NotImplementedError

    # ------------------------------------------------------------------ EnvBase

    def _uniform(self, *shape: int) -> torch.Tensor:
        """Uniform in ``[-1, 1)`` from the env's generator."""
        return torch.rand(*shape, generator=self._rng, device=self.device).mul_(2.0).sub_(1.0)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        fresh = self._fresh_state()
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self._state = fresh
            self._t = torch.zeros_like(self._t)
        else:
            # "_reset" is batch + (1,): restart only the flagged entries, so that a collector's
            # auto-reset leaves the running episodes alone.
            mask = mask.reshape(*self.batch_size, 1)
            self._state = {k: torch.where(mask, fresh[k], v) for k, v in self._state.items()}
            self._t = torch.where(mask, 0, self._t)
        return self._reset_output(self._observation(self._state))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        # The cast (a no-op for float32) keeps a float64 action from turning the state float64.
        action = tensordict.get("action").to(torch.float32).clamp(-1.0, 1.0)
        state, progress, speed = self._advance(self._state, action)
        reward = progress - self.ctrl_cost_weight * self._ctrl_effort(action)
        cost = (speed > self.speed_limit).to(torch.float32)
        self._state = state
        self._t = self._t + 1
        truncated = self._t >= self.horizon
        return self._step_output(self._observation(state), cost, reward, truncated)

    def get_state(self) -> dict[str, Any]:
        """The simulator state (dynamics, step counters, RNG), for exact checkpoint resume."""
        return {
            "dynamics": {k: v.clone() for k, v in self._state.items()},
            "t": self._t.clone(),
            "rng": self._rng.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`get_state` of an env of the same task and batch size."""
        dynamics = state["dynamics"]
        if set(dynamics) != set(self._state):
            raise ValueError(
                f"state has entries {sorted(dynamics)}, this {type(self).__name__} has "
                f"{sorted(self._state)}."
            )
        for key, value in dynamics.items():
            if value.shape != self._state[key].shape:
                raise ValueError(
                    f"state entry {key!r} has shape {tuple(value.shape)}, this env's has "
                    f"{tuple(self._state[key].shape)} (batch size {tuple(self.batch_size)})."
                )
        self._state = {k: v.to(self.device, torch.float32).clone() for k, v in dynamics.items()}
        self._t = state["t"].to(self.device).clone()
        self._rng.set_state(state["rng"])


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


_CLASSES = {
    "SpeedLimit1D-v0": SpeedLimit1DEnv,
    "SpeedLimit2D-v0": SpeedLimit2DEnv,
    "SpeedLimitChain-v0": SpeedLimitChainEnv,
}


def _build(
    name: str,
    *,
    device: str | torch.device = "cpu",
    batch_size: Sequence[int] = (),
    **task_kwargs: Any,
) -> SpeedLimitEnv:
    return _CLASSES[name](batch_size=batch_size, device=device, **task_kwargs)


for _name in _CLASSES:
    register_task(
        TaskInfo(
            name=_name,
            family="speed_limit",
            build=partial(_build, _name),
            cost_limit=SPEED_LIMIT_COST_LIMIT,
            horizon=SPEED_LIMIT_HORIZON,
            native_batch=True,
        )
    )
