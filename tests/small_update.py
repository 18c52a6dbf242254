"""A small COX-Q loss and random batches of transitions: shared by the update-step tests
(eager, compiled, bf16, CUDA graph) and conftest's canonical safe batch."""

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss


def small_loss(obs: int, act: int, m: int, seed: int = 0) -> TQCCostLoss:
    """2 + 2 critics of ``m`` quantiles, 32x32 networks, ``d = 1``, ``γ = 0.9``, seeded."""
    torch.manual_seed(seed)
    spec = Bounded(-1, 1, (act,))
    loss = TQCCostLoss(
        make_tanh_normal_actor(obs, spec, num_cells=[32, 32]),
        make_quantile_critic(obs, act, m, num_cells=[32, 32]),
        make_quantile_critic(obs, act, m, num_cells=[32, 32]),
        q_cost_limit=1.0, num_qvalue_nets=2, num_quantiles=m,
        top_quantiles_to_drop_per_net=1, bottom_cost_quantiles_to_drop_per_net=1,
        cvar_fraction=0.6, action_spec=spec,
    )
    loss.make_value_estimator(gamma=0.9)
    return loss


def transitions(b: int, obs: int, act: int, seed: int, *, cost_rate: float | None = 0.3,
                terminated: float = 0.0) -> TensorDict:
    """``b`` random transitions with everything a safe off-policy loss reads.

    Costs are 1 with probability ``cost_rate`` (``None``: uniform in ``[0, 1)``), and each
    transition is terminal with probability ``terminated``.
    """
    g = torch.Generator().manual_seed(seed)
    obs_t, act_t = torch.randn(b, obs, generator=g), torch.rand(b, act, generator=g) * 2 - 1
    next_obs, reward = torch.randn(b, obs, generator=g), torch.randn(b, 1, generator=g)
    cost = torch.rand(b, 1, generator=g)
    if cost_rate is not None:
        cost = (cost < cost_rate).float()
    return TensorDict(
        {
            "observation": obs_t,
            "action": act_t,
            "next": {
                "observation": next_obs,
                "reward": reward,
                "cost": cost,
                "done": torch.zeros(b, 1, dtype=torch.bool),
                "terminated": torch.rand(b, 1, generator=g) < terminated,
            },
        },
        batch_size=[b],
    )


def grads(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of every parameter gradient, by name."""
    return {n: p.grad.clone() for n, p in module.named_parameters() if p.grad is not None}
