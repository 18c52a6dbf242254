"""The speed-limit tasks' shared machinery: the constants, specs, resets, step and state."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase

from coxq_torchrl.envs.batched import BatchedCMDP
from coxq_torchrl.envs.toy_hazard import _check_batch_size, _check_int, _check_range

__all__ = [
    "SPEED_LIMIT_EPISODE_COST_LIMIT", "SPEED_LIMIT_GAMMA", "SPEED_LIMIT_HORIZON", "SpeedLimitEnv"
]

SPEED_LIMIT_HORIZON = 200
# Full throttle is above the threshold on 187 of the 200 steps, the reference threshold
# controllers on 0 (1-D, chain) and ~3 (2-D); D = 5 lets a policy spend a few steps above the
# limit but not ride there.
SPEED_LIMIT_EPISODE_COST_LIMIT = 5.0
SPEED_LIMIT_GAMMA = 0.99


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

