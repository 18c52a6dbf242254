"""Safe dm-control velocity tasks: the DeepMind Control Suite's run/hop tasks with a speed cost.

The five locomotion tasks of the DeepMind Control Suite whose reward asks for speed get the same
kind of per-step cost as Safety-Gymnasium's velocity tasks (docs/ALGORITHM.md, "Benchmark
families"): ``cost = 1.0 if speed > threshold else 0.0`` (strict). The speed is read, after every
control step, through the very ``Physics`` helper the task's reward reads at that moment, so cost
and reward always see the same sensor value:

======================== =============== ================================ ====== ========= ===
id                       dm-control task speed signal (sensor)            target threshold obs
======================== =============== ================================ ====== ========= ===
``SafeCheetahRun-dmc``   cheetah/run     ``torso_subtreelinvel`` x        10     5.0       17
``SafeWalkerRun-dmc``    walker/run      ``torso_subtreelinvel`` x        8      4.0       24
``SafeHopperHop-dmc``    hopper/hop      ``torso_subtreelinvel`` x        2      1.0       15
``SafeQuadrupedRun-dmc`` quadruped/run   ``velocimeter`` x (torso frame)  5      2.5       78
``SafeHumanoidRun-dmc``  humanoid/run    planar norm of                   10     5.0       67
                                         ``torso_subtreelinvel`` (x, y)
======================== =============== ================================ ====== ========= ===

The speed is read through the reward's own helper: ``Physics.speed()`` (cheetah, hopper),
``Physics.horizontal_velocity()`` (walker), ``Physics.torso_velocity()[0]`` (quadruped) and
the norm of ``Physics.center_of_mass_velocity()[:2]`` (humanoid; its torso is the root body, so
the torso subtree's velocity is the whole body's mass-centre velocity). "obs" is the size of
the flat ``"observation"`` vector.

How the thresholds were chosen: Safety-Gymnasium set each threshold to half the speed an
unconstrained agent reaches, which needs trained agents we do not have here. We use half of the
speed the task's own reward asks for instead (its ``_RUN_SPEED`` / ``_HOP_SPEED`` constant,
the lower edge of the reward's ``tolerance`` bounds, the "target" column). The constants are
imported from dm-control itself, so the thresholds follow the installed suite. The signed
components (cheetah, walker, hopper, quadruped) make fast backward motion free, as in
Safety-Gymnasium; humanoid's reward is direction-free, so its cost is too.

Environment contract (before :func:`~coxq_torchrl.envs.make_env`'s transforms): one float64
``"observation"`` vector, the key the gymnasium velocity tasks use, made by dm-control's own
flattening (``flat_observation=True``: the task's observation dict concatenated in the task's
order), plus a float64 scalar ``"cost"`` (0.0 at reset: the world starts cost-free). The
wrapper renames dm-control's ``"observations"`` itself rather than appending a ``CatTensors``:
``make_env`` would then nest two ``TransformedEnv`` (TorchRL warns and unwraps them), and
``make_env(...).base_env`` stays the wrapper, whose ``physics`` gives the simulation state.
Episodes last 1000 control steps and end by dm-control's time limit, which TorchRL reports as
``truncated`` (``terminated`` stays ``False``; none of these tasks terminates early). No
rendering is needed, so no ``MUJOCO_GL`` backend is required. dm-control's ``suite`` (whose
import prints a GLFW "DISPLAY missing" warning on machines without a display) is imported only
when a dm-control task is built or :data:`DMC_VELOCITY_TASKS` is read, not when the task
registry is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import torch
from dm_control.rl import control
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.dm_control import DMControlWrapper

from coxq_torchrl import _compat
from coxq_torchrl.envs.cost_info import CostInfoReader
from coxq_torchrl.envs.registry import register_family

__all__ = [
    "DMC_VELOCITY_TASKS",  # noqa: F822 (module __getattr__, built on first use)
    "DMCVelocityTask",
    "SafeDMControlWrapper",
    "build_dmc_velocity",
]

HORIZON = 1000
EPISODE_COST_LIMIT = 25.0
GAMMA = 0.99


# Module-level functions (not lambdas) so that tasks and envs stay picklable for ParallelEnv.
def _torso_x_speed(physics: control.Physics) -> float:
    # cheetah.Physics.speed / hopper.Physics.speed: torso_subtreelinvel[0].
    return float(physics.speed())


def _walker_speed(physics: control.Physics) -> float:
    return float(physics.horizontal_velocity())


def _quadruped_speed(physics: control.Physics) -> float:
    return float(physics.torso_velocity()[0])


def _humanoid_speed(physics: control.Physics) -> float:
    return float(np.linalg.norm(physics.center_of_mass_velocity()[[0, 1]]))


@dataclass(frozen=True)
class DMCVelocityTask:
    """Constants of one safe dm-control velocity task.

    Attributes:
        name: the id used by :func:`~coxq_torchrl.envs.make_env`.
        domain: dm-control suite domain (``"cheetah"``, ...).
        task: dm-control task within the domain (``"run"``, ``"hop"``).
        target_speed: the speed the task's reward asks for (dm-control's constant).
        speed: reads the task's speed from its ``Physics`` (the reward's own helper).
        threshold: the speed above which a step costs 1 (half of ``target_speed``).

    Examples:
        >>> from coxq_torchrl.envs.dmc_velocity import DMC_VELOCITY_TASKS
        >>> task = DMC_VELOCITY_TASKS["SafeHopperHop-dmc"]
        >>> task.target_speed, task.threshold
        (2, 1.0)
    """

    name: str
    domain: str
    task: str
    target_speed: float
    speed: Callable[[control.Physics], float]

    @property
    def threshold(self) -> float:
        return self.target_speed / 2


# name -> (domain, task, name of the domain module's target-speed constant, speed reader)
_TASKS: dict[str, tuple[str, str, str, Callable[[control.Physics], float]]] = {
    "SafeCheetahRun-dmc": ("cheetah", "run", "_RUN_SPEED", _torso_x_speed),
    "SafeWalkerRun-dmc": ("walker", "run", "_RUN_SPEED", _walker_speed),
    "SafeHopperHop-dmc": ("hopper", "hop", "_HOP_SPEED", _torso_x_speed),
    "SafeQuadrupedRun-dmc": ("quadruped", "run", "_RUN_SPEED", _quadruped_speed),
    "SafeHumanoidRun-dmc": ("humanoid", "run", "_RUN_SPEED", _humanoid_speed),
}


@cache
def _task_table() -> dict[str, DMCVelocityTask]:
    import importlib

    table = {}
    for name, (domain, task, constant, speed) in _TASKS.items():
        module = importlib.import_module(f"dm_control.suite.{domain}")
        table[name] = DMCVelocityTask(name, domain, task, getattr(module, constant), speed)
    return table


def __getattr__(name: str):
    # DMC_VELOCITY_TASKS reads dm-control's constants: built on first use (see the docstring).
    if name == "DMC_VELOCITY_TASKS":
        return _task_table()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class SafeDMControlWrapper(DMControlWrapper):
    """TorchRL's ``DMControlWrapper`` with a per-step speed cost and one observation vector.

    After every step the wrapper reads ``speed(physics)`` and reports
    ``info["cost"] = 1.0 if speed > threshold else 0.0``; a
    :class:`~coxq_torchrl.envs.CostInfoReader` copies it into the output as a float64 scalar
    ``"cost"`` (and raises if it were ever missing). Reset reports cost 0.0. dm-control's
    flattened observation (its ``"observations"`` entry) is exposed as ``"observation"``, the
    key every other task family uses.

    Args:
        env: a dm-control ``control.Environment`` loaded with
            ``environment_kwargs={"flat_observation": True}``.
        threshold: speed above which a step costs 1 (``> 0``).
        speed: reads the speed from ``env.physics``; it runs right after each step, when the
            physics holds exactly the state the task's reward was computed from.
        device: device of the output tensors.

    Raises:
        ValueError: a non-positive threshold, or an env whose observations are not flat.

    Examples:
        >>> from dm_control import suite
        >>> env = suite.load("cheetah", "run", environment_kwargs={"flat_observation": True})
        >>> env = SafeDMControlWrapper(env, threshold=5.0, speed=lambda p: p.speed())
        >>> td = env.rand_step(env.reset())
        >>> td["observation"].shape, td["next", "cost"].item() in (0.0, 1.0)
        (torch.Size([17]), True)
    """

    def __init__(
        self,
        env: control.Environment,
        *,
        threshold: float,
        speed: Callable[[control.Physics], float],
        device: str | torch.device = "cpu",
    ) -> None:
        if not threshold > 0:
            raise ValueError(f"threshold must be a speed > 0, got {threshold!r}.")
        if not callable(speed):
            raise ValueError(f"speed must map a dm-control Physics to a float, got {speed!r}.")
        obs_keys = list(env.observation_spec()) if hasattr(env, "observation_spec") else None
        if obs_keys != [control.FLAT_OBSERVATION_KEY]:
            raise ValueError(
                f"SafeDMControlWrapper needs one flat observation vector, got observation keys "
                f"{obs_keys}; load the env with "
                f"suite.load(..., environment_kwargs={{'flat_observation': True}})."
            )
        self.threshold = float(threshold)
        self._speed_fn = speed
        super().__init__(env, device=device)
        self.set_info_dict_reader(CostInfoReader())

    @property
    def physics(self) -> control.Physics:
        """The dm-control ``Physics`` being simulated (e.g. to inspect or set its state)."""
        return _compat.wrapped_env(self).physics

    def speed(self) -> float:
        """The task's speed in the current physics state (what the last step's cost used)."""
        return float(self._speed_fn(_compat.wrapped_env(self).physics))

    def _make_specs(self, env: control.Environment) -> None:
        super()._make_specs(env)
        flat = self.observation_spec[control.FLAT_OBSERVATION_KEY]
        self.observation_spec = Composite(
            observation=flat, shape=self.batch_size, device=self.device
        )

    @staticmethod
    def _rename(observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {"observation": observation[control.FLAT_OBSERVATION_KEY]}

    def _output_transform(self, timestep_tuple):
        obs, reward, terminated, truncated, done, info = super()._output_transform(timestep_tuple)
        # dm-control has just computed the reward from this physics state; nothing runs between
        # that and here, so the cost reads the same sensor values.
        info = {**info, "cost": 1.0 if self.speed() > self.threshold else 0.0}
        return self._rename(obs), reward, terminated, truncated, done, info

    def _reset_output_transform(self, reset_data):
        obs, _, _, _, _, info = super()._output_transform(reset_data)
        return self._rename(obs), {**info, "cost": 0.0}

    def __repr__(self) -> str:
        task = type(_compat.wrapped_env(self).task).__name__
        return f"{type(self).__name__}(task={task}, threshold={self.threshold})"


def build_dmc_velocity(
    name: str, *, device: str | torch.device = "cpu", **task_kwargs: Any
) -> EnvBase:
    """One TorchRL env of a safe dm-control velocity task (no project transforms yet).

    Args:
        name: one of :data:`DMC_VELOCITY_TASKS` (e.g. ``"SafeCheetahRun-dmc"``).
        device: device of the output tensors.
        **task_kwargs: none are accepted: pixel observations, frame skipping or another time
            limit would change the benchmark (per-step cost, 1000-step horizon).

    Raises:
        ValueError: unknown ``name``.
        TypeError: any keyword argument in ``task_kwargs`` (the message names them).

    Examples:
        >>> env = build_dmc_velocity("SafeHopperHop-dmc")
        >>> sorted(env.observation_spec.keys())
        ['cost', 'observation']
    """
    if name not in _TASKS:
        raise ValueError(
            f"unknown dm-control velocity task {name!r}; valid: {', '.join(_TASKS)}."
        )
    if task_kwargs:
        raise TypeError(
            f"{name} accepts no task keyword arguments, got {sorted(task_kwargs)}: pixel "
            f"observations, frame skipping or a different time limit would change the "
            f"benchmark (one cost per control step, {HORIZON}-step episodes)."
        )
    from dm_control import suite

    spec = _task_table()[name]
    env = suite.load(spec.domain, spec.task, environment_kwargs={"flat_observation": True})
    return SafeDMControlWrapper(env, threshold=spec.threshold, speed=spec.speed, device=device)


def _register() -> None:
    register_family(
        "dmc_velocity", _TASKS, build_dmc_velocity, episode_cost_limit=EPISODE_COST_LIMIT,
        horizon=HORIZON, gamma=GAMMA,
        accepted_kwargs=lambda name: (),  # build_dmc_velocity refuses every task keyword
    )


_register()
