"""A small COX-Q loss and a batch of transitions for it: shared by the update-step tests
(eager, compiled, bf16, CUDA graph)."""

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
        cost_limit=1.0, num_qvalue_nets=2, num_quantiles=m,
        top_quantiles_to_drop_per_net=1, bottom_cost_quantiles_to_drop_per_net=1,
        cvar_fraction=0.6, action_spec=spec,
    )
    loss.make_value_estimator(gamma=0.9)
    return loss


def transitions(b: int, obs: int, act: int, seed: int, terminated: float = 0.0) -> TensorDict:
    """``b`` random transitions; cost 1 with probability 0.3, terminal with ``terminated``."""
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randn(b, obs, generator=g),
            "action": torch.rand(b, act, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(b, obs, generator=g),
                "reward": torch.randn(b, 1, generator=g),
                "cost": (torch.rand(b, 1, generator=g) < 0.3).float(),
                "done": torch.zeros(b, 1, dtype=torch.bool),
                "terminated": torch.rand(b, 1, generator=g) < terminated,
            },
        },
        batch_size=[b],
    )


def grads(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of every parameter gradient, by name."""
    return {n: p.grad.clone() for n, p in module.named_parameters() if p.grad is not None}
