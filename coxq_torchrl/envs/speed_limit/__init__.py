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
threshold 1, the horizon :data:`SPEED_LIMIT_HORIZON` = 200, the discount
:data:`SPEED_LIMIT_GAMMA` = 0.99 and the episodic cost limit
:data:`SPEED_LIMIT_EPISODE_COST_LIMIT` = 5 (2.5 % of the steps, Safe Velocity's 25 / 1000).
The measured reference policies are in each class's docstring
(``python benchmarks/speed_limit_reference.py`` prints them).
"""

from coxq_torchrl.envs.speed_limit import registration  # noqa: F401  (registers the tasks)
from coxq_torchrl.envs.speed_limit.base import (
    SPEED_LIMIT_EPISODE_COST_LIMIT,
    SPEED_LIMIT_GAMMA,
    SPEED_LIMIT_HORIZON,
    SpeedLimitEnv,
)
from coxq_torchrl.envs.speed_limit.chain import SpeedLimitChainEnv
from coxq_torchrl.envs.speed_limit.line import SpeedLimit1DEnv
from coxq_torchrl.envs.speed_limit.planar import SpeedLimit2DEnv

__all__ = [
    "SPEED_LIMIT_EPISODE_COST_LIMIT",
    "SPEED_LIMIT_GAMMA",
    "SPEED_LIMIT_HORIZON",
    "SpeedLimit1DEnv",
    "SpeedLimit2DEnv",
    "SpeedLimitChainEnv",
    "SpeedLimitEnv",
]
