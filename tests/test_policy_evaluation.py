"""Policy evaluation on the toy CMDP: critics trained by the loss alone reach the Monte-Carlo
values of a fixed stochastic policy (docs/ALGORITHM.md, "Critics").

Constant-critic contracts check one target by hand; this checks what they cannot, over many
updates: the discount, the termination/truncation flags and the bootstrapped targets together.
The toy episodes are truncated after 50 steps and never terminate; the loss bootstraps through
truncation, so the values it learns are those of the never-ending task, which the Monte-Carlo
rollouts estimate without a time limit (150 steps: 0.95^150 < 5e-4).
"""

import pytest
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import SoftUpdate

from coxq_torchrl.envs import make_env
from coxq_torchrl.envs.toy_hazard import ToyHazardEnv
from coxq_torchrl.modules import make_quantile_critic
from coxq_torchrl.objectives import TQCCostLoss, cost_mean, reward_mean

GAMMA = 0.95
UPDATES = 2000
MC_ROLLOUTS, MC_STEPS = 256, 150


def fixed_policy():
    """a = tanh(u), u ~ N(3 (goal − position), I): straight through the hazard to the goal,
    then hovering there (its bonus is paid every step, so what truncation bootstraps matters)."""
    last = nn.Linear(6, 4)
    actor = ProbabilisticActor(
        TensorDictModule(nn.Sequential(last, NormalParamExtractor()), in_keys=["observation"],
                         out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=make_env("ToyHazard-v0").action_spec_unbatched,
        distribution_class=TanhNormal, return_log_prob=False)
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()  # the scale half stays at its mapping's 1.0
        last.weight[0, 2] = 3.0  # loc_x from goal_x − x
        last.weight[1, 3] = 3.0  # loc_y from goal_y − y
    for p in actor.parameters():
        p.requires_grad_(False)
    return actor


def monte_carlo(actor, held):
    """Discounted return and cost of (s, a) then the policy, averaged over many rollouts."""
    env = ToyHazardEnv(batch_size=[MC_ROLLOUTS], horizon=100_000)
    env.set_seed(7)
    returns, costs = [], []
    for s in held:
        td = env.reset()
        # Start every copy at the held-out position.
        env._pos = s["observation"][:2].expand(MC_ROLLOUTS, 2).clone()
        env._dist = env._goal_distance(env._pos)
        td["observation"] = s["observation"].expand(MC_ROLLOUTS, 6).clone()
        ret = torch.zeros(MC_ROLLOUTS)
        cost = torch.zeros(MC_ROLLOUTS)
        for t in range(MC_STEPS):
            if t == 0:
                td["action"] = s["action"].expand(MC_ROLLOUTS, 2).clone()
            else:
                td = actor(td)
            nxt = env.step(td)["next"]
            ret += GAMMA**t * nxt["reward"].squeeze(-1)
            cost += GAMMA**t * nxt["cost"].squeeze(-1)
            td = nxt.clone()
        returns.append(ret.mean())
        costs.append(cost.mean())
    return torch.stack(returns), torch.stack(costs)


@pytest.mark.slow
def test_critics_converge_to_the_monte_carlo_values_of_a_fixed_policy():
    torch.manual_seed(0)
    actor = fixed_policy()

    def critic():
        return make_quantile_critic(6, 2, 8, num_cells=[64, 64])

    # No atom dropped: TQC's truncation is a deliberate bias, not what is measured here.
    loss = TQCCostLoss(actor, critic(), critic(), q_cost_limit=1.0, num_qvalue_nets=2,
                       num_quantiles=8, top_quantiles_to_drop_per_net=0,
                       bottom_cost_quantiles_to_drop_per_net=0, cvar_fraction=0.5,
                       alpha_init=1e-8, fixed_alpha=True)  # α ≈ 0: the plain return
    loss.make_value_estimator(gamma=GAMMA)

    env = make_env("ToyHazard-v0", num_envs=100, seed=0)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        data = env.rollout(50, actor, break_when_any_done=False)  # 100 truncated episodes
        held = make_env("ToyHazard-v0", num_envs=4, seed=123).rollout(
            30, actor, break_when_any_done=False)[:, ::6].reshape(-1)  # 20 held-out (s, a)
    assert data["next", "truncated"][:, -1].all() and not data["next", "terminated"].any()
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(5000), batch_size=256)
    buffer.extend(data.reshape(-1).select(*loss.in_keys))

    # Only the critics learn, from the loss's critic terms.
    params = [*loss.qvalue_network_params.values(True, True),
              *loss.cost_qvalue_network_params.values(True, True)]
    optimizer = torch.optim.Adam(params, lr=2e-3)
    target_update = SoftUpdate(loss, tau=0.05)
    for _ in range(UPDATES):
        out = loss(buffer.sample())
        (out["loss_qvalue"] + out["loss_cost_qvalue"]).backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        target_update.step()

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        mc_return, mc_cost = monte_carlo(actor, held)
        q_r = reward_mean(loss.critic_quantiles(held, signal="reward"))
        q_c = cost_mean(loss.critic_quantiles(held, signal="cost"))
    # Non-trivial values (printed on failure): large returns (the goal bonus) and costs.
    assert mc_return.max() > 5 and mc_cost.max() > 1, (mc_return, mc_cost)
    # Within 10 %: the mean absolute error over the held-out states, relative to their mean
    # magnitude (a per-state ratio is meaningless where a value is ~0, e.g. past the hazard).
    assert (q_r - mc_return).abs().mean() < 0.1 * mc_return.abs().mean()
    assert (q_c - mc_cost).abs().mean() < 0.1 * mc_cost.abs().mean()
