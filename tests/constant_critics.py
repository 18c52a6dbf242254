"""Constant critics and a replayable actor: the loss tests' hand-computable small case.

The critics are :class:`AffineQ` modules, ``q = bias + obs_w·obs[..., 0] + act_w·Σ action``;
with ``obs_w = act_w = 0`` every critic outputs a known constant per quantile. The loss copies
(and re-initialises) one critic module into its ensembles, so each test writes per-critic values
straight into the ensembles' ``TensorDictParams`` (leading dim ``N``).

The actor is a TanhNormal over fixed ``loc``/``scale`` parameters. Its draws are replayed from
the seed: the loss draws the next-state action ``ε'`` (shape ``B, A``) first and the current
action ``ε`` second, so ``manual_seed(s); randn(B, A); randn(B, A)`` gives both, and
``log π = Σ_A [−ε²/2 − log σ − ½ log 2π − log(1 − tanh²(μ + σ ε))]`` is computed here by hand.

Small case used throughout (N = 2 critics per signal, M = 2 quantiles, τ = (.25, .75),
``k_r = k_c = 1`` so 2 of the 4 pooled atoms are dropped, γ = 0.5 unless said otherwise):

* target reward critics (1, 4), (2, 3): pooled (1, 2, 3, 4), drop top 2 → atoms (1, 2)
* target cost critics (.5, 3), (1, 2): pooled (.5, 1, 2, 3), drop bottom 2 → atoms (2, 3)
* online reward critics (1, 2.5), (0, 4): Q_r^mean = 7.5/4 = 1.875
* online cost critics (2, 3), (1, 1.5): CVaR over the upper half (slot 1) = (3 + 1.5)/2 = 2.25
"""

import functools
import math

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor, TanhNormal

from coxq_torchrl.objectives import TQCCostLoss

OBS, ACT = 3, 2
LOC, SCALE = (0.1, -0.2), (0.5, 0.3)
GAMMA = 0.5
TINY_ALPHA = 1e-12  # α·log π ≈ 1e-12: below float32 resolution of the O(1) values

TARGET_R = [[1.0, 4.0], [2.0, 3.0]]
TARGET_C = [[0.5, 3.0], [1.0, 2.0]]
ONLINE_R = [[1.0, 2.5], [0.0, 4.0]]
ONLINE_C = [[2.0, 3.0], [1.0, 1.5]]
Q_R_MEAN = 1.875
Q_C_CVAR = 2.25

ENSEMBLES = (
    "qvalue_network_params",
    "target_qvalue_network_params",
    "cost_qvalue_network_params",
    "target_cost_qvalue_network_params",
)


class AffineQ(nn.Module):
    """``bias + obs_w·obs[..., :1] + act_w·Σ action``: M outputs, constant when weights are 0."""

    def __init__(self, m):
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(m))
        self.obs_w = nn.Parameter(torch.zeros(1))
        self.act_w = nn.Parameter(torch.zeros(1))

    def forward(self, obs, action):
        return self.bias + self.obs_w * obs[..., :1] + self.act_w * action.sum(-1, keepdim=True)


class ConstActor(nn.Module):
    """loc and scale independent of the observation (0·obs keeps the graph connected)."""

    def __init__(self, loc=LOC, scale=SCALE):
        super().__init__()
        self.loc = nn.Parameter(torch.tensor(loc))
        self.log_scale = nn.Parameter(torch.tensor(scale).log())

    def forward(self, obs):
        zero = 0.0 * obs.sum(-1, keepdim=True)
        return self.loc + zero, self.log_scale.exp() + zero


def prefixed(prefix, name):
    """``name`` under ``prefix`` (a nested key), or ``name`` itself when ``prefix`` is None."""
    return name if prefix is None else (prefix, name)


def make_actor(net=None, prefix=None):
    net = ConstActor() if net is None else net
    k = functools.partial(prefixed, prefix)
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=[k("observation")], out_keys=[k("loc"), k("scale")]),
        in_keys=[k("loc"), k("scale")],
        out_keys=[k("action")],
        spec=Bounded(-1, 1, (ACT,)),
        distribution_class=TanhNormal,
    )


def make_critic(m=2, net=None, prefix=None):
    k = functools.partial(prefixed, prefix)
    return TensorDictModule(
        AffineQ(m) if net is None else net,
        in_keys=[k("observation"), k("action")],
        out_keys=[k("state_action_value")],
    )


SMALL = dict(
    num_qvalue_nets=2,
    num_quantiles=2,
    top_quantiles_to_drop_per_net=1,
    bottom_cost_quantiles_to_drop_per_net=1,
    cvar_fraction=0.5,
)


def make_loss(cls=TQCCostLoss, gamma=GAMMA, actor=None, critics=None, **kwargs):
    options = dict(SMALL) if cls is TQCCostLoss else {}
    options.update(q_cost_limit=2.0, fixed_alpha=True, alpha_init=TINY_ALPHA)
    options.update(kwargs)
    m = options.get("num_quantiles", 1)
    r_critic, c_critic = critics if critics is not None else (make_critic(m), make_critic(m))
    loss = cls(make_actor() if actor is None else actor, r_critic, c_critic, **options)
    loss.make_value_estimator(gamma=gamma)
    return loss


def set_critics(loss, name, bias, obs_w=0.0, act_w=0.0):
    """Write per-critic constants into one ensemble (leading dim N)."""
    params = getattr(loss, name)
    n = params.batch_size[0]
    with torch.no_grad():
        params["module", "bias"].copy_(torch.as_tensor(bias, dtype=torch.float32))
        for key, value in (("obs_w", obs_w), ("act_w", act_w)):
            value = torch.as_tensor(value, dtype=torch.float32).reshape(-1, 1).expand(n, 1)
            params["module", key].copy_(value)


def set_small_case(loss, **weights):
    set_critics(loss, "target_qvalue_network_params", TARGET_R, **weights.get("target_r", {}))
    set_critics(loss, "target_cost_qvalue_network_params", TARGET_C, **weights.get("target_c", {}))
    set_critics(loss, "qvalue_network_params", ONLINE_R, **weights.get("online_r", {}))
    set_critics(loss, "cost_qvalue_network_params", ONLINE_C, **weights.get("online_c", {}))


def make_batch(reward, cost, terminated, done=None, obs0=None, action=None, seed=0):
    reward = torch.tensor(reward, dtype=torch.float32).reshape(-1, 1)
    b = reward.shape[0]
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, OBS, generator=gen)
    if obs0 is not None:
        obs[:, 0] = torch.tensor(obs0)
    terminated = torch.tensor(terminated).reshape(b, 1)
    done = terminated.clone() if done is None else torch.tensor(done).reshape(b, 1)
    if action is None:
        action = torch.rand(b, ACT, generator=gen) * 2 - 1
    return TensorDict(
        {
            "observation": obs,
            "action": torch.as_tensor(action, dtype=torch.float32),
            "next": {
                "observation": torch.randn(b, OBS, generator=gen),
                "reward": reward,
                "cost": torch.tensor(cost, dtype=torch.float32).reshape(b, 1),
                "done": done,
                "terminated": terminated,
            },
        },
        batch_size=[b],
    )


def replay_eps(seed, b, draws=2):
    """The standard-normal draws the loss makes after ``manual_seed(seed)``: next, then current."""
    torch.manual_seed(seed)
    return [torch.randn(b, ACT) for _ in range(draws)]


def tanh_normal(eps, loc=LOC, scale=SCALE):
    """(action, log π) of ``tanh(μ + σ ε)``, by hand, in float64."""
    loc = torch.as_tensor(loc, dtype=torch.float64)
    scale = torch.as_tensor(scale, dtype=torch.float64)
    u = loc + scale * eps.double()
    log_prob = (
        -0.5 * eps.double() ** 2
        - scale.log()
        - 0.5 * math.log(2 * math.pi)
        - torch.log1p(-(torch.tanh(u) ** 2))
    ).sum(-1)
    return torch.tanh(u), log_prob


def close(actual, expected, tol=1e-5):
    expected = torch.as_tensor(expected, dtype=torch.float64)
    torch.testing.assert_close(actual.double(), expected, rtol=tol, atol=tol)


# B = 3: a normal step, a termination, and a truncation (done but not terminated).
TERM_BATCH = dict(
    reward=[1.0, -0.5, 2.0],
    cost=[0.0, 1.0, 0.5],
    terminated=[False, True, False],
    done=[False, True, True],
)
