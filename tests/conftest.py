"""Shared fixtures: the canonical safe batch, actor, critics and loss, and one checkpointed
toy run.

The small case every loss test starts from: observations of size 3, actions of size 2 in
``[-1, 1]``, the library's MLP actor and quantile critics (16 hidden units), and a
:class:`TQCCostLoss` with 2 critics of 4 quantiles per signal. Factories (``make_*``) take
the options a test changes; the plain fixtures are their defaults. Helpers called outside a
test (module-level setups, ``--record`` scripts) import the ``*_of`` builders directly.
The hydra configs and training runs the trainer tests share are in :mod:`toy_run`.
"""

import pytest
import torch
from small_update import transitions
from torchrl.data import Bounded
from toy_run import CHECKPOINTED_RUN, compose_config, run_and_close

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


def safe_batch_of(b: int = 8, seed: int = 0, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, *,
                  cost_rate: float | None = None, terminated: float = 0.0):
    """``b`` random transitions with everything a safe off-policy loss reads: costs uniform in
    ``[0, 1)`` and none terminal unless ``cost_rate`` / ``terminated`` say otherwise (see
    :func:`small_update.transitions`)."""
    return transitions(b, obs_dim, act_dim, seed, cost_rate=cost_rate, terminated=terminated)


def actor_of(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, *, spec: Bounded | None = None,
             hidden: list[int] = HIDDEN):
    """The library's tanh-normal actor; actions in ``[-1, 1]`` unless ``spec`` bounds them."""
    spec = Bounded(-1, 1, (act_dim,)) if spec is None else spec
    return make_tanh_normal_actor(obs_dim, spec, num_cells=hidden)


def critics_of(m: int = QUANTILES, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, *,
               hidden: list[int] = HIDDEN):
    """A (reward, cost) pair of quantile critics with ``m`` outputs."""
    return tuple(make_quantile_critic(obs_dim, act_dim, m, num_cells=hidden) for _ in range(2))


def coxq_loss_of(cls=TQCCostLoss, *, seed: int | None = 0, gamma: float = 0.9,
                 obs_dim: int = OBS_DIM, spec: Bounded | None = None,
                 hidden: list[int] = HIDDEN, critic_hidden: list[int] | None = None, **kwargs):
    """A loss on :func:`actor_of` and :func:`critics_of`, with its value estimator.

    The actor, then the reward critic, then the cost critic are drawn after
    ``torch.manual_seed(seed)`` (``seed=None``: from the global generator as it stands); the
    actor is ``loss.actor_network``. ``spec`` bounds the actions (default ``[-1, 1]^2``),
    ``hidden`` sizes the actor and, unless ``critic_hidden`` is given, the critics.
    ``TQCCostLoss`` starts from :data:`SMALL_LOSS`; other classes (``SACLagLoss``,
    ``CALLoss``) fix their critic shapes and get only its ``q_cost_limit`` and ``lambda_init``.
    """
    if cls is TQCCostLoss:
        options = dict(SMALL_LOSS)
    else:
        options = {k: SMALL_LOSS[k] for k in ("q_cost_limit", "lambda_init")}
    options.update(kwargs)
    spec = Bounded(-1, 1, (ACT_DIM,)) if spec is None else spec
    act_dim = spec.shape[-1]
    if seed is not None:
        torch.manual_seed(seed)
    actor = actor_of(obs_dim, act_dim, spec=spec, hidden=hidden)
    critics = critics_of(options.get("num_quantiles", 1), obs_dim, act_dim,
                         hidden=hidden if critic_hidden is None else critic_hidden)
    loss = cls(actor, *critics, **options)
    loss.make_value_estimator(gamma=gamma)
    return loss


@pytest.fixture(scope="session")
def checkpointed_run(tmp_path_factory):
    """The run directory of one :data:`~toy_run.CHECKPOINTED_RUN`, trained once per session:
    checkpoints ``frames_160`` and ``frames_200``. Tests only read it; one that damages a run
    does so to a :func:`~toy_run.copy_run` of it."""
    from coxq_torchrl.trainers import Trainer  # the trainer stack only where a run is needed

    run_dir = tmp_path_factory.mktemp("checkpointed_run")
    run_and_close(Trainer(compose_config(*CHECKPOINTED_RUN), run_dir))
    return run_dir


@pytest.fixture
def make_safe_batch():
    """Factory: ``make_safe_batch(b=8, seed=0, obs_dim=3, act_dim=2, *, cost_rate=None,
    terminated=0.0)``."""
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
    """Factory: ``make_coxq_loss(cls=TQCCostLoss, *, seed=0, gamma=0.9, obs_dim=3, spec=None,
    hidden=[16], critic_hidden=None, **loss_kwargs)``."""
    return coxq_loss_of


@pytest.fixture
def coxq_loss():
    return coxq_loss_of()
