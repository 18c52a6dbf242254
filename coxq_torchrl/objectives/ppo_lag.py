"""PPOLagLoss: PPO's clipped surrogate on the PID-Lagrangian advantage, with a cost value head."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from torch import Tensor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.objectives.pid_lagrangian import PIDLagrangian

__all__ = ["PPOLagLoss"]


class PPOLagLoss(ClipPPOLoss):
    r"""CPPO-PID's loss: TorchRL's ``ClipPPOLoss`` on ``A = norm(Â_r, Â_c; λ)``, plus a cost critic.

    :meth:`compute_advantages` runs TorchRL's :class:`~torchrl.objectives.value.GAE` twice on a
    rollout (time last): on the reward with the value head ``V_r`` (``"state_value"``) and on
    ``("next", "cost")`` with the cost head ``V_c`` (``"cost_state_value"``), writing
    ``"reward_advantage"`` / ``"value_target"`` and ``"cost_advantage"`` /
    ``"cost_value_target"``. As OmniSafe's on-policy buffer does, the reward advantage is then
    standardised over the rollout, ``(Â_r − mean) / (std + 1e-8)``, and the cost advantage
    centred, ``Â_c − mean``. :meth:`forward` combines them with the controller's λ
    (:meth:`PIDLagrangian.combine`, e.g. ``(Â_r − λÂ_c)/(1 + λ)``), and returns

    * ``loss_objective``: ``−mean min(ρ A, clip(ρ, 1 ± ε) A)``, ``ρ = π(a|s)/π_old(a|s)``,
    * ``loss_entropy``: ``−entropy_coef · mean H[π(·|s)]``,
    * ``loss_critic``: ``mean (V_r(s) − value_target)² + critic_l2 · Σ θ_r²``,
    * ``loss_cost_critic``: ``mean (V_c(s) − cost_value_target)² + critic_l2 · Σ θ_c²``,

    and the detached ``entropy``, ``clip_fraction``, ``kl_approx`` and ``lambda``. λ itself is
    updated by the trainer, once per rollout, from the episodic cost (:class:`PIDLagrangian`).

    Args:
        actor_network: a ``ProbabilisticActor`` that writes ``"action_log_prob"``.
        critic_network: the reward value head (``"state_value"``).
        cost_critic_network: the cost value head (``"cost_state_value"``).
        pid: the multiplier's controller.

    Keyword Args:
        gamma: discount of both signals (OmniSafe: ``gamma = cost_gamma = 0.99``).
        gae_lambda, cost_gae_lambda: GAE λ of the reward and the cost (default 0.95).
        clip_epsilon: PPO's ε (default 0.2).
        entropy_coef: entropy bonus (default 0).
        critic_l2: weight of the squared-parameter penalty on both critics (default 0.001).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from coxq_torchrl.modules.ppo_networks import make_ppo_networks
        >>> nets = make_ppo_networks(3, 2, num_cells=[8])
        >>> loss = PPOLagLoss(nets.actor, nets.critic, nets.cost_critic,
        ...                   PIDLagrangian(episode_cost_limit=1.0), gamma=0.99)
        >>> obs = TensorDict(observation=torch.randn(2, 5, 3), batch_size=[2, 5])
        >>> with torch.no_grad():
        ...     rollout = nets.actor(obs)
        >>> rollout["next"] = TensorDict({
        ...     "observation": torch.randn(2, 5, 3), "reward": torch.randn(2, 5, 1),
        ...     "cost": torch.rand(2, 5, 1), "done": torch.zeros(2, 5, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(2, 5, 1, dtype=torch.bool)}, batch_size=[2, 5])
        >>> rollout = loss.compute_advantages(rollout)
        >>> out = loss(rollout.reshape(-1))
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_cost_critic', 'loss_critic', 'loss_entropy', 'loss_objective']
    """

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule,
        cost_critic_network: TensorDictModule,
        pid: PIDLagrangian,
        *,
        gamma: float,
        gae_lambda: float = 0.95,
        cost_gae_lambda: float = 0.95,
        clip_epsilon: float = 0.2,
        entropy_coef: float = 0.0,
        critic_l2: float = 0.001,
    ) -> None:
        if not 0 < clip_epsilon < 1:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {clip_epsilon!r}.")
        if not entropy_coef >= 0:
            raise ValueError(f"entropy_coef must be >= 0, got {entropy_coef!r}.")
        if not critic_l2 >= 0:
            raise ValueError(f"critic_l2 must be >= 0, got {critic_l2!r}.")
        for name, value in (("gae_lambda", gae_lambda), ("cost_gae_lambda", cost_gae_lambda)):
            if not 0 <= value <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}.")
        if not 0 <= gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {gamma!r}.")
        super().__init__(
            actor_network,
            critic_network,
            clip_epsilon=clip_epsilon,
            entropy_bonus=True,
            entropy_coeff=entropy_coef,
            critic_coeff=1.0,
            loss_critic_type="l2",
            normalize_advantage=False,
        )
        self.set_keys(advantage="lagrangian_advantage")
        self.cost_critic_network = cost_critic_network
        self.pid = pid
        self.critic_l2 = float(critic_l2)
        self.reward_gae = GAE(gamma=gamma, lmbda=gae_lambda, value_network=critic_network)
        self.reward_gae.set_keys(advantage="reward_advantage", value_target="value_target")
        self.cost_gae = GAE(gamma=gamma, lmbda=cost_gae_lambda, value_network=cost_critic_network)
        self.cost_gae.set_keys(
            reward="cost",
            advantage="cost_advantage",
            value_target="cost_value_target",
            value="cost_state_value",
        )

    @torch.no_grad()
    def compute_advantages(self, rollout: TensorDictBase) -> TensorDictBase:
        """GAE of reward and cost on a rollout ``(*envs, T)``; standardised / centred in place."""
        if ("next", "cost") not in rollout.keys(True):
            raise missing_cost_error(("next", "cost"), "the rollout")
        self.reward_gae(rollout)
        self.cost_gae(rollout)
        adv_r = rollout.get("reward_advantage")
        adv_c = rollout.get("cost_advantage")
        rollout.set("reward_advantage", (adv_r - adv_r.mean()) / (adv_r.std(correction=0) + 1e-8))
        rollout.set("cost_advantage", adv_c - adv_c.mean())
        return rollout

    @staticmethod
    def _l2(params) -> Tensor:
        return sum(p.pow(2).sum() for p in params)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The four losses and logging scalars for one minibatch of a processed rollout."""
        td = tensordict.copy()
        td.set(
            self.tensor_keys.advantage,
            self.pid.combine(td.get("reward_advantage"), td.get("cost_advantage")),
        )
        out = super().forward(td)
        cost_value = self.cost_critic_network(
            td.select(*self.cost_critic_network.in_keys).copy()
        ).get("cost_state_value")
        loss_cost = (cost_value - td.get("cost_value_target")).pow(2).mean()
        if self.critic_l2:
            # ClipPPOLoss holds the reward critic's parameters functionally (with its buffers,
            # e.g. the observation statistics, which are not penalised).
            reward_params = [
                p for p in self.critic_network_params.values(True, True)
                if isinstance(p, torch.nn.Parameter)
            ]
            loss_critic = out.get("loss_critic") + self.critic_l2 * self._l2(reward_params)
            out.set("loss_critic", loss_critic)
            cost_params = self.cost_critic_network.parameters()
            loss_cost = loss_cost + self.critic_l2 * self._l2(cost_params)
        out.set("loss_cost_critic", loss_cost)
        out.set("lambda", torch.tensor(self.pid.multiplier))
        return out
