"""Saving and restoring the simulator state of the project's envs, for exact resume.

A checkpoint that resumes exactly must put every env back mid-episode: positions and
velocities, step counters, and the env's own random generators. TorchRL envs have no common API
for that, so this module handles the envs ``make_env`` builds: ``TransformedEnv`` (the
transforms' buffers travel in ``env.transform.state_dict()``), ``SerialEnv`` of copies,
:class:`~coxq_torchrl.envs.toy_hazard.ToyHazardEnv` and the speed-limit tasks
(:class:`~coxq_torchrl.envs.speed_limit.SpeedLimitEnv`; ``get_state``/``set_state``), TorchRL's
``GymWrapper`` over gymnasium MuJoCo envs (MuJoCo's full physics state, the env's NumPy
generator and the ``TimeLimit`` counter, plus ``get_task_state()`` where the env has it, as
the Safe Navigation tasks do). Anything else raises :class:`UnsupportedEnvState`,
and callers decide what to do (the trainer restarts episodes and says so).
"""

from __future__ import annotations

import copy
from typing import Any

from torchrl.envs import EnvBase, GymWrapper, SerialEnv, TransformedEnv

from coxq_torchrl import _compat

__all__ = ["UnsupportedEnvState", "get_env_state", "set_env_state"]


class UnsupportedEnvState(NotImplementedError):
    """The env's simulator state cannot be captured (e.g. a ParallelEnv or dm-control)."""


def _gym_layers(env) -> list:
    layers = [env]
    while hasattr(layers[-1], "env"):
        layers.append(layers[-1].env)
    return layers


def _gym_state(gym_env) -> dict[str, Any]:
    layers = _gym_layers(gym_env)
    base = layers[-1]
    if not (hasattr(base, "model") and hasattr(base, "data")):
        raise UnsupportedEnvState(f"{type(base).__name__} is not a gymnasium MuJoCo env.")
    # The whole MjData, not just (qpos, qvel): gymnasium's envs read derived quantities such
    # as body positions that MuJoCo computed before the last integration step.
    physics = copy.deepcopy(base.data)
    counters = {i: _compat.gym_counters(layer) for i, layer in enumerate(layers)}
    state = {
        "physics": physics,
        "np_random": copy.deepcopy(base.np_random.bit_generator.state),
        "counters": counters,
    }
    if hasattr(base, "get_task_state"):
        # Envs that keep episode state outside MjData (the navigation tasks' goal, button
        # timer and layout) expose it through this hook.
        state["task"] = copy.deepcopy(base.get_task_state())
    return state


def _set_gym_state(gym_env, state: dict[str, Any]) -> None:
    import mujoco

    layers = _gym_layers(gym_env)
    base = layers[-1]
    mujoco.mj_copyData(base.data, base.model, state["physics"])
    base.np_random.bit_generator.state = copy.deepcopy(state["np_random"])
    for i, values in state["counters"].items():
        _compat.set_gym_counters(layers[i], values)
    if "task" in state:
        base.set_task_state(copy.deepcopy(state["task"]))


def get_env_state(env: EnvBase) -> dict[str, Any]:
    """A picklable snapshot of ``env``'s simulator state (not its transforms' buffers)."""
    if isinstance(env, TransformedEnv):
        return {"base": get_env_state(env.base_env)}
    if isinstance(env, SerialEnv):
        return {"copies": [get_env_state(e) for e in _compat.serial_env_copies(env)]}
    if hasattr(env, "get_state") and callable(env.get_state):
        return {"native": env.get_state()}
    if isinstance(env, GymWrapper):
        return {"gym": _gym_state(_compat.wrapped_env(env))}
    raise UnsupportedEnvState(
        f"cannot capture the simulator state of {type(env).__name__}; supported: make_env's "
        f"TransformedEnv/SerialEnv of ToyHazard, SpeedLimit* or gymnasium MuJoCo tasks."
    )


def set_env_state(env: EnvBase, state: dict[str, Any]) -> None:
    """Restore a snapshot taken with :func:`get_env_state` on an env built the same way."""
    if isinstance(env, TransformedEnv):
        return set_env_state(env.base_env, state["base"])
    if isinstance(env, SerialEnv):
        copies = [] if env.is_closed else _compat.serial_env_copies(env)
        if len(copies) == len(state["copies"]):
            for sub, sub_state in zip(copies, state["copies"], strict=True):
                set_env_state(sub, sub_state)
            return None
        raise ValueError("the SerialEnv must be started and have as many copies as the snapshot.")
    if "native" in state:
        return env.set_state(state["native"])
    if "gym" in state:
        return _set_gym_state(_compat.wrapped_env(env), state["gym"])
    raise UnsupportedEnvState(f"snapshot keys {sorted(state)} do not fit {type(env).__name__}.")
