"""CPPO-PID's networks: a running observation normaliser, a Gaussian actor with a learned
state-independent log-std, and reward / cost value heads (OmniSafe's on-policy architecture)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

__all__ = ["RunningObservationNorm", "PPONetworks", "make_ppo_networks"]


class RunningObservationNorm(nn.Module):
    """``(x − mean) / max(std, 1e-2)`` with the mean and variance of every observation seen.

    The statistics are buffers (checkpointed with ``state_dict``) and change only through
    :meth:`update`, so a policy's outputs stay fixed while its rollout is being optimised.
    Before any update it is the identity. ``enabled=False`` makes it the identity for good.

    Examples:
        >>> import torch
        >>> norm = RunningObservationNorm(1)
        >>> norm.update(torch.tensor([[1.0], [3.0]]))
        >>> norm(torch.tensor([[2.0], [4.0]]))  # mean 2, std 1
        tensor([[0.],
                [2.]])
    """

    def __init__(self, dim: int, *, enabled: bool = True, min_std: float = 1e-2) -> None:
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}.")
        self.enabled, self.min_std = enabled, min_std
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge a batch ``(..., dim)`` into the running moments (Chan et al.'s parallel form)."""
        if not self.enabled:
            return
        x = x.reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = float(x.shape[0])
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, correction=0)
        total = float(self.count) + n
        delta = b_mean - self.mean
        if float(self.count) == 0:
            self.mean.copy_(b_mean)
            self.var.copy_(b_var)
        else:
            m2 = self.var * float(self.count) + b_var * n + delta**2 * float(self.count) * n / total
            self.mean.add_(delta * n / total)
            self.var.copy_(m2 / total)
        self.count.fill_(total)

    def forward(self, x: Tensor) -> Tensor:
        if not self.enabled or float(self.count) == 0:
            return x
        std = self.var.sqrt().clamp_min(self.min_std)
        return ((x - self.mean) / std).to(x.dtype)


class _GaussianHead(nn.Module):
    """``loc = MLP(norm(obs))``, ``scale = exp(log_std)`` (state-independent, learned)."""

    def __init__(self, norm: RunningObservationNorm, mlp: nn.Module, act_dim: int, log_std: float):
        super().__init__()
        self.norm, self.mlp = norm, mlp
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std)))

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        loc = self.mlp(self.norm(obs))
        return loc, self.log_std.exp().expand_as(loc)


class _Normalised(nn.Module):
    def __init__(self, norm: RunningObservationNorm, mlp: nn.Module):
        super().__init__()
        self.norm, self.mlp = norm, mlp

    def forward(self, obs: Tensor) -> Tensor:
        return self.mlp(self.norm(obs))


class PPONetworks(nn.Module):
    """The actor, the reward value head ``"state_value"`` and the cost head ``"cost_state_value"``.

    One :class:`RunningObservationNorm` feeds all three; ``state_dict`` holds everything.
    """

    def __init__(self, actor: ProbabilisticActor, critic: ValueOperator,
                 cost_critic: ValueOperator, obs_norm: RunningObservationNorm) -> None:
        super().__init__()
        self.actor, self.critic, self.cost_critic = actor, critic, cost_critic
        self.obs_norm = obs_norm


def make_ppo_networks(
    observation_dim: int,
    action_dim: int,
    *,
    num_cells: Sequence[int] = (64, 64),
    log_std_init: float = 0.0,
    normalize_observations: bool = True,
) -> PPONetworks:
    """OmniSafe's on-policy networks: tanh MLPs, ``N(loc(s), diag(exp(log_std))²)`` actor.

    The actor writes ``"loc"``, ``"scale"``, ``"action"`` and ``"action_log_prob"``; its
    distribution is unbounded (the env clips the action to its bounds), and the deterministic
    action is ``loc``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> nets = make_ppo_networks(3, 2, num_cells=[8])
        >>> td = nets.actor(TensorDict(observation=torch.randn(4, 3), batch_size=[4]))
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([4, 2]), torch.Size([4]))
        >>> nets.cost_critic(td)["cost_state_value"].shape
        torch.Size([4, 1])
    """
    cells = list(num_cells)
    if observation_dim < 1 or action_dim < 1:
        raise ValueError(
            f"observation_dim and action_dim must be >= 1, got {observation_dim}, {action_dim}."
        )
    norm = RunningObservationNorm(observation_dim, enabled=normalize_observations)

    def mlp(out: int) -> MLP:
        return MLP(in_features=observation_dim, out_features=out, num_cells=cells,
                   activation_class=nn.Tanh)

    head = _GaussianHead(norm, mlp(action_dim), action_dim, log_std_init)
    actor = ProbabilisticActor(
        TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    critic = ValueOperator(_Normalised(norm, mlp(1)), in_keys=["observation"])
    cost_critic = ValueOperator(
        _Normalised(norm, mlp(1)), in_keys=["observation"], out_keys=["cost_state_value"]
    )
    return PPONetworks(actor, critic, cost_critic, norm)
