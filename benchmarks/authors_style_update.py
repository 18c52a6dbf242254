"""The authors' navigation update step, rebuilt from its description (not their code).

What is reproduced, as the COX-Q authors' PyTorch navigation program structures one update
(5 reward + 5 cost critics x 32 quantiles, 256x256 MLPs, batch 256, policy delay 2):

* each critic is its own ``nn.Module`` in a ``ModuleList``; the ensemble is a Python loop;
* the quantile Huber loss is pairwise: a ``(B, N, M, N·M)`` tensor of every current quantile
  against every pooled target atom;
* separate backward passes: reward critics, cost critics, and every second update the actor
  (whose loss also back-propagates into both critic ensembles, gradients then discarded) and
  the multiplier;
* no truncation of the pooled atoms; the cost target uses the deterministic next action; the
  actor's penalty weight uses the batch-mean cost CVaR over the upper half of the quantiles;
  a linear multiplier with its own Adam, clamped to [0, 100];
* Polyak averaging one parameter at a time.

Used by ``bench_loss_update.py`` (mode ``authors``) to time it beside ours in one process.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torch import nn


def _mlp(inp: int, out: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
        nn.Linear(hidden, out),
    )


class _Actor(nn.Module):
    def __init__(self, obs: int, act: int, hidden: int) -> None:
        super().__init__()
        self.net = _mlp(obs, 2 * act, hidden)

    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        std = log_std.clamp(-20, 2).exp()
        if deterministic:
            return torch.tanh(mean), None
        u = mean + std * torch.randn_like(mean)
        log_prob = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
        log_prob = log_prob - (2 * (torch.log(torch.tensor(2.0)) - u - nn.functional.softplus(
            -2 * u))).sum(-1)
        return torch.tanh(u), log_prob


def _pairwise_quantile_huber(current_BNM: torch.Tensor, target_BK: torch.Tensor) -> torch.Tensor:
    m = current_BNM.shape[-1]
    tau = (torch.arange(m, device=current_BNM.device, dtype=current_BNM.dtype) + 0.5) / m
    delta = target_BK[:, None, None, :] - current_BNM[..., None]  # B, N, M, K
    abs_delta = delta.abs()
    huber = torch.where(abs_delta > 1, abs_delta - 0.5, 0.5 * delta.pow(2))
    return (torch.abs(tau[None, None, :, None] - (delta.detach() < 0).float()) * huber).mean()


def authors_style_update(
    obs: int, act: int, n: int, m: int, hidden: int, *, device: torch.device,
    gamma: float = 0.975, tau: float = 0.005, alpha: float = 1e-5, q_cost_limit: float = 1.0,
    policy_delay: int = 2,
) -> Callable[[TensorDictBase], None]:
    """One update step per call, in the structure described in the module docstring."""
    actor = _Actor(obs, act, hidden).to(device)
    rewards = nn.ModuleList(_mlp(obs + act, m, hidden) for _ in range(n)).to(device)
    costs = nn.ModuleList(_mlp(obs + act, m, hidden) for _ in range(n)).to(device)
    rewards_t, costs_t = copy.deepcopy(rewards), copy.deepcopy(costs)
    for p in (*rewards_t.parameters(), *costs_t.parameters()):
        p.requires_grad_(False)
    lam = nn.Parameter(torch.tensor(0.01, device=device))
    opt_actor = torch.optim.Adam(actor.parameters(), lr=3e-4)
    opt_r = torch.optim.Adam(rewards.parameters(), lr=3e-4)
    opt_c = torch.optim.Adam(costs.parameters(), lr=3e-4)
    opt_lam = torch.optim.Adam([lam], lr=5e-4)
    tail = m // 2
    count = [0]

    def ensemble(nets: nn.ModuleList, o: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([o, a], dim=-1)
        return torch.stack([net(x) for net in nets], dim=1)  # B, N, M

    def critic_step(nets, nets_t, opt, o, a, next_o, next_a, entropy, step_signal, done):
        with torch.no_grad():
            atoms = ensemble(nets_t, next_o, next_a).flatten(1).sort(dim=-1).values
            if entropy is not None:
                atoms = atoms - alpha * entropy.unsqueeze(-1)
            target = step_signal + gamma * (1 - done) * atoms
        current = ensemble(nets, o, a)
        loss = _pairwise_quantile_huber(current, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return current.detach()

    def step(batch: TensorDictBase) -> None:
        o, a = batch["observation"], batch["action"]
        nxt = batch["next"]
        next_o, done = nxt["observation"], nxt["terminated"].float()
        with torch.no_grad():
            next_a, next_logp = actor(next_o)
            next_a_det, _ = actor(next_o, deterministic=True)
        critic_step(rewards, rewards_t, opt_r, o, a, next_o, next_a, next_logp, nxt["reward"], done)
        q_c = critic_step(costs, costs_t, opt_c, o, a, next_o, next_a_det, None, nxt["cost"], done)
        count[0] += 1
        if count[0] % policy_delay == 0:
            new_a, logp = actor(o)
            q_r_pi = ensemble(rewards, o, new_a).mean(dim=(1, 2))
            q_c_pi = ensemble(costs, o, new_a).sort(-1).values[..., -tail:].mean(dim=(1, 2))
            cvar_buffer = q_c.sort(-1).values[..., -tail:].mean()
            weight = (lam.detach() + (cvar_buffer - q_cost_limit)).clamp_min(0)
            loss_pi = (alpha * logp - q_r_pi + weight * q_c_pi).mean()
            opt_actor.zero_grad()
            loss_pi.backward()  # also fills both critic ensembles' gradients, discarded
            opt_actor.step()
            opt_r.zero_grad()
            opt_c.zero_grad()
            loss_lam = -lam * (cvar_buffer - q_cost_limit)
            opt_lam.zero_grad()
            loss_lam.backward()
            opt_lam.step()
            with torch.no_grad():
                lam.clamp_(0, 100)
        with torch.no_grad():
            for nets, nets_t in ((rewards, rewards_t), (costs, costs_t)):
                for p, p_t in zip(nets.parameters(), nets_t.parameters(), strict=True):
                    p_t.mul_(1 - tau).add_(tau * p)

    return step
