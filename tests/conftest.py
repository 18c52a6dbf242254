"""Shared fixtures: the canonical safe batch, actor, critics and loss.

The small case every loss test starts from: observations of size 3, actions of size 2 in
``[-1, 1]``, the library's MLP actor and quantile critics (16 hidden units), and a
:class:`TQCCostLoss` with 2 critics of 4 quantiles per signal. Factories (``make_*``) take
the options a test changes; the plain fixtures are their defaults.
"""

import pytest
import torch
from small_update import transitions
from torchrl.data import Bounded

from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss

OBS_DIM, ACT_DIM, QUANTILES, HIDDEN = 3, 2, 4, [16]

# The small TQCCostLoss: 2 critics x 4 quantiles per signal, one atom per critic dropped.
SMALL_LOSS = dict(
    num_qvalue_nets=2,
    num_quantiles=QUANTILES,
    top_quantiles_to_drop_per_net=1,
    bottom_cost_quantiles_to_drop_per_net=1,
    cvar_fraction=0.5,
    q_cost_limit=0.1,
    lambda_init=2.0,
)


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    # Two cores are shared by the test runner and MuJoCo; more torch threads only oversubscribe.
    torch.set_num_threads(1)


def safe_batch_of(b: int = 8, seed: int = 0, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM):
    """``b`` random transitions with everything a safe off-policy loss reads (none terminal)."""
    return transitions(b, obs_dim, act_dim, seed, cost_rate=None)


def actor_of(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM):
    return make_tanh_normal_actor(obs_dim, Bounded(-1, 1, (act_dim,)), num_cells=HIDDEN)


def critics_of(m: int = QUANTILES, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM):
    """A (reward, cost) pair of quantile critics with ``m`` outputs."""
    return tuple(make_quantile_critic(obs_dim, act_dim, m, num_cells=HIDDEN) for _ in range(2))


def coxq_loss_of(cls=TQCCostLoss, *, seed: int = 0, gamma: float = 0.9, **kwargs):
    """A loss on :func:`actor_of` and :func:`critics_of`, seeded, with its value estimator.

    ``TQCCostLoss`` starts from :data:`SMALL_LOSS`; other classes (``SACLagLoss``,
    ``CALLoss``) fix their critic shapes and get only its ``q_cost_limit`` and ``lambda_init``.
    """
    if cls is TQCCostLoss:
        options = dict(SMALL_LOSS)
    else:
        options = {k: SMALL_LOSS[k] for k in ("q_cost_limit", "lambda_init")}
    options.update(kwargs)
    torch.manual_seed(seed)
    loss = cls(actor_of(), *critics_of(options.get("num_quantiles", 1)), **options)
    loss.make_value_estimator(gamma=gamma)
    return loss


@pytest.fixture
def make_safe_batch():
    """Factory: ``make_safe_batch(b=8, seed=0)``."""
    return safe_batch_of


@pytest.fixture
def safe_batch():
    return safe_batch_of()


@pytest.fixture
def actor():
    torch.manual_seed(0)
    return actor_of()


@pytest.fixture
def critics():
    torch.manual_seed(1)
    return critics_of()


@pytest.fixture
def make_coxq_loss():
    """Factory: ``make_coxq_loss(cls=TQCCostLoss, seed=0, gamma=0.9, **loss_kwargs)``."""
    return coxq_loss_of


@pytest.fixture
def coxq_loss():
    return coxq_loss_of()
