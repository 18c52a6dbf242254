"""Envs that go wrong on purpose, registered as tasks for the reliability tests.

``FaultyToy-v0`` is the toy CMDP with one planted fault: at env step ``fault_step`` (counted
from construction, over the whole batch) entry ``fault_key`` of env ``fault_env`` becomes
``fault_value`` (NaN by default). Importing this module registers it.
"""

from __future__ import annotations

import math

from coxq_torchrl.envs.registry import _TASKS, TaskInfo, register_task
from coxq_torchrl.envs.toy_hazard import ToyHazardEnv

NAME = "FaultyToy-v0"


class FaultyToyEnv(ToyHazardEnv):
    def __init__(self, *, fault_key="reward", fault_step=10, fault_env=0,
                 fault_value=math.nan, **kwargs):
        super().__init__(**kwargs)
        self.fault_key, self.fault_step = fault_key, fault_step
        self.fault_env, self.fault_value = fault_env, fault_value
        self.steps = 0

    def _step(self, tensordict):
        out = super()._step(tensordict)
        self.steps += 1
        if self.steps == self.fault_step:
            value = out.get(self.fault_key).clone()
            if self.batch_size:
                value[self.fault_env, 0] = self.fault_value
            else:
                value[0] = self.fault_value
            out.set(self.fault_key, value)
        return out


def build(*, device="cpu", batch_size=(), **kwargs):
    return FaultyToyEnv(batch_size=batch_size, device=device, **kwargs)


if NAME not in _TASKS:
    register_task(TaskInfo(name=NAME, family="test", build=build, episode_cost_limit=2.0,
                           horizon=50, gamma=0.95, native_batch=True))
