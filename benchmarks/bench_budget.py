"""Time per env step of ToyHazard-v0 with an adapting ``CostRecentBudget``, and its own share.

Two numbers per batch size (``num_envs``), each the median over ``--repeats`` runs:

* ``env step``: one ``env.step`` of ``make_env("ToyHazard-v0", num_envs=B)`` with the budget
  appended and unfrozen (one Adam step per transition, ``B`` per env step);
* ``budget``: the budget's own work in that step, ``budget.observe`` on ``B`` costs (window
  push and ``B`` Adam steps), timed on its own.

One torch thread; CPU time of this process (``time.process_time``), so that other
processes sharing the cores inflate it less than wall time. Run it against two checkouts to
compare them:

    PYTHONPATH=. python benchmarks/bench_budget.py [--steps 2000] [--repeats 7] [--envs 1 8]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from coxq_torchrl.envs import make_env
from coxq_torchrl.transforms import CostRecentBudget


def _budget() -> CostRecentBudget:
    # The toy preset's window and lr; unfrozen: every transition takes its Adam step.
    return CostRecentBudget(q_cost_limit=0.8, gamma=0.95, window=500, lr=3e-3, frozen=False)


def env_step_seconds(num_envs: int, steps: int) -> float:
    env = make_env("ToyHazard-v0", num_envs=num_envs, seed=0)
    env.append_transform(_budget())
    td = env.reset()
    actions = [env.action_spec.rand() for _ in range(steps)]
    for action in actions[:50]:  # warm-up (allocator, first calls)
        td.set("action", action)
        td = env.step_and_maybe_reset(td)[1]
    start = time.process_time()
    for action in actions:
        td.set("action", action)
        td = env.step_and_maybe_reset(td)[1]
    return (time.process_time() - start) / steps


def observe_seconds(num_envs: int, steps: int) -> float:
    budget = _budget()
    gen = torch.Generator().manual_seed(0)
    costs = [(torch.rand(num_envs, 1, generator=gen) < 0.1).float() for _ in range(steps)]
    for c in costs[:50]:
        budget.observe(c)
    start = time.process_time()
    for c in costs:
        budget.observe(c)
    return (time.process_time() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--envs", type=int, nargs="*", default=[1, 8])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"{args.steps} steps x {args.repeats} repeats (medians, microseconds)")
    print(f"{'num_envs':>8s} {'env step':>10s} {'budget':>10s}")
    for n in args.envs:
        step = statistics.median(env_step_seconds(n, args.steps) for _ in range(args.repeats))
        own = statistics.median(observe_seconds(n, args.steps) for _ in range(args.repeats))
        print(f"{n:8d} {step * 1e6:10.1f} {own * 1e6:10.1f}")


if __name__ == "__main__":
    main()
