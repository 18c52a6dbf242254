"""Return and cost per episode of reference policies on the ``SpeedLimit*-v0`` tasks.

Run: ``python benchmarks/speed_limit_reference.py [--episodes N] [--seed S]``. For each task,
``N`` episodes (one batch of ``N`` envs built by ``make_env`` with ``seed=S``, one full horizon)
of:

* ``random``: uniform actions in the box (TorchRL's ``rand_action``, global torch seed ``S``);
* ``full throttle``: :meth:`~coxq_torchrl.envs.SpeedLimitEnv.full_throttle_action`;
* ``threshold``: the hand-written cruise controller,
  :meth:`~coxq_torchrl.envs.SpeedLimitEnv.cruise_action` at its default target
  (``CRUISE_FRACTION`` of the limit);
* contrasts on the harder tasks: on ``SpeedLimit2D-v0`` the cruise at 0.95 of the limit and
  the default cruise blind to the wind (``use_wind=False``); on ``SpeedLimitChain-v0`` the
  chain's mean speed held at the same target with thrusts alternating ±0.5 around it (uneven
  thrust that rings the springs).

It prints a markdown table: the mean ± std of the episode return, the mean and max of the
episode cost, and the fraction of episodes whose cost exceeds the task's limit D.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from coxq_torchrl.envs import SpeedLimitEnv, get_task, make_env

TASKS = ("SpeedLimit1D-v0", "SpeedLimit2D-v0", "SpeedLimitChain-v0")
Policy = Callable[[TensorDictBase], TensorDictBase] | None


def _alternating(base: SpeedLimitEnv) -> Policy:
    def policy(td: TensorDictBase) -> TensorDictBase:
        v = td["observation"][..., : base.num_masses]
        target = base.CRUISE_FRACTION * base.speed_limit
        mean = base.DRAG * target + base.CRUISE_GAIN * (target - v.mean(-1, keepdim=True))
        sign = torch.ones(base.num_masses)
        sign[1::2] = -1.0
        return td.set("action", (mean + 0.5 * sign).clamp(-1.0, 1.0))

    return policy


def policies(name: str, base: SpeedLimitEnv) -> dict[str, Policy]:
    """The reference policies of one task, as ``rollout`` policies."""
    out: dict[str, Policy] = {
        "random": None,
        "full throttle": lambda td: td.set("action", base.full_throttle_action()),
        f"threshold ({base.CRUISE_FRACTION:g} x limit)": lambda td: td.set(
            "action", base.cruise_action(td["observation"])
        ),
    }
    if name == "SpeedLimit2D-v0":
        out["threshold (0.95 x limit)"] = lambda td: td.set(
            "action", base.cruise_action(td["observation"], 0.95 * base.speed_limit)
        )
        out["threshold, blind to the wind"] = lambda td: td.set(
            "action", base.cruise_action(td["observation"], use_wind=False)
        )
    if name == "SpeedLimitChain-v0":
        out["threshold mean, alternating thrust"] = _alternating(base)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    print(f"{args.episodes} episodes per row, env seed {args.seed}, torch seed {args.seed}\n")
    print("| task | policy | return | cost (mean) | cost (max) | episodes with cost > D |")
    print("|---|---|---|---|---|---|")
    for name in TASKS:
        task = get_task(name)
        env = make_env(name, num_envs=args.episodes, seed=args.seed)
        for label, policy in policies(name, env.base_env).items():
            env.set_seed(args.seed)
            torch.manual_seed(args.seed)
            td = env.rollout(task.horizon, policy, break_when_any_done=False)
            ret = td["next", "reward"].sum(1).squeeze(-1)
            cost = td["next", "cost"].sum(1).squeeze(-1)
            over = (cost > task.episode_cost_limit).float().mean().item()
            print(
                f"| {name} (D = {task.episode_cost_limit:g}) | {label} | {ret.mean():.1f} ± "
                f"{ret.std():.1f} | {cost.mean():.2f} | {cost.max():.0f} | {100 * over:.1f} % |"
            )


if __name__ == "__main__":
    main()
