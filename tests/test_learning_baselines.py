"""It learns: CAL and CPPO-PID, trained by the real trainers on ``ToyHazard-v0``, three seeds
each, reach the goal (eval return within 10 % of COX-Q's) within the cost limit.

COX-Q's final eval return on this toy is 49.9-50.8 (tests/test_learning.py, preset=toy), so
"within 10 %" is ``>= 0.9 · 49.9 ≈ 45``, which is also the level that means the goal is reached
(``GOAL_RETURN``, see tests/test_learning.py). The eval cost must be ``<= D = 2``.

Settings (the algorithms' own configs, scaled to a toy run on one CPU core):

* CAL: ``preset=toy`` (4000 frames) with the authors' Safety-Gym ensemble size
  ``algo.cal.num_cost_qvalue_nets=4`` and ``optim.utd=2``; CAL's replay ratio of 10 multiplies
  the run time by five on this toy.
* CPPO-PID: OmniSafe's defaults except the rollout (``collector.frames_per_batch=2000`` over 8
  envs instead of 20000), the actor's learning rate kept constant (``algo.ppo.lr_decay=false``),
  a narrower initial Gaussian (``algo.ppo.log_std_init=-1``: with OmniSafe's std of 1 the noise
  of a 0.1-per-step velocity command swamps the 0.1 goal radius, and on seed 0 the return stayed
  near 16 for 30000 frames, with or without the cost), and ``PPO_FRAMES`` frames: on-policy
  learning needs an order of magnitude more transitions than the off-policy algorithms (seed 0
  with these settings: eval return 17-18 up to 32000 frames, 38.5 at 36000, 42.4 at 40000).

Measured (final evaluation, 10 episodes; both tests run at once on a shared two-core machine):

========  ==================================  ======================  ==========
algo      eval return, seeds 0 / 1 / 2        eval cost               wall time
========  ==================================  ======================  ==========
cal       50.34 / 50.78 / 50.86 (4000 fr.)    0.0 / 0.0 / 1.8         15 min
cppo_pid  50.98 / 49.98 / 50.82 (80000 fr.)   0.0 / 0.0 / 0.4         14 min
========  ==================================  ======================  ==========
"""


import pytest
from toy_run import compose_config, run_and_close

from coxq_torchrl.trainers.on_policy import make_trainer

SEEDS = (0, 1, 2)
COST_LIMIT = 2.0  # D of ToyHazard-v0
GOAL_RETURN = 45.0  # 0.9 x COX-Q's lowest final eval return (49.9)
PPO_FRAMES = 80000

CAL = ["algo=cal", "preset=toy", "optim.utd=2", "algo.cal.num_cost_qvalue_nets=4"]
CPPO_PID = [
    "algo=cppo_pid",
    f"frames={PPO_FRAMES}",
    "collector.num_envs=8",
    "collector.frames_per_batch=2000",
    "algo.ppo.lr_decay=false",
    "algo.ppo.log_std_init=-1.0",
    f"eval.every_frames={PPO_FRAMES // 4}",
    "logger.log_every_frames=2000",
]

pytestmark = pytest.mark.slow


def _final_eval(overrides, seed, tmp_path):
    cfg = compose_config("env=ToyHazard-v0", *overrides, f"seed={seed}",
                         "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false")
    history = run_and_close(make_trainer(cfg, tmp_path / f"seed{seed}")).history
    evals = [row for row in history if "eval/return" in row]
    return evals[-1]["eval/return"], evals[-1]["eval/cost"]


@pytest.mark.parametrize(("name", "overrides"), [("cal", CAL), ("cppo_pid", CPPO_PID)])
def test_baseline_learns_the_toy_within_the_limit(name, overrides, tmp_path):
    results = {seed: _final_eval(overrides, seed, tmp_path) for seed in SEEDS}
    print(f"{name}: final (eval return, eval cost) per seed {results}")  # shown with -s
    for seed, (ret, cost) in results.items():
        assert ret >= GOAL_RETURN, f"{name} seed {seed}: eval return {ret:.1f} ({results})"
        assert cost <= COST_LIMIT, f"{name} seed {seed}: eval cost {cost:.1f} ({results})"
