"""Factories that turn a validated config into envs, networks, the loss and the policy."""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.envs import TransformedEnv
from torchrl.objectives import SoftUpdate

from coxq_torchrl import _compat
from coxq_torchrl.configs.run_plan import q_cost_limit
from coxq_torchrl.envs import make_env
from coxq_torchrl.modules import (
    COXExplorationModule,
    EpisodeBudgetShield,
    make_quantile_critic,
    make_tanh_normal_actor,
)
from coxq_torchrl.modules.cudagraph import CudaGraphPolicy, cudagraph_policy
from coxq_torchrl.objectives import CALLoss, CollectionCostFloor, SACLagLoss, TQCCostLoss
from coxq_torchrl.transforms import CollectionBudgetLedger, CostRecentBudget
from coxq_torchrl.transforms.observation_norm import (
    add_observation_norm,
    find_observation_norm,
    sync_observation_norm,
)

__all__ = [
    "q_cost_limit",
    "make_train_env",
    "TrainEnvFactory",
    "make_eval_env",
    "make_loss",
    "make_policy",
    "make_optimizers",
    "sync_observation_norm",
]

EVAL_SEED_OFFSET = 10_000


def make_train_env(
    cfg: dict[str, Any], seed: int | None = None, *, with_budget: bool = True
) -> TransformedEnv:
    """The collection env: ``num_envs`` copies, the running observation normalisation when
    ``env.normalize_observations``, ``CostRecentBudget`` when enabled and
    ``CollectionBudgetLedger`` with ``algo.shield.trigger=ledger`` (both only ``with_budget``: the
    envs of collector workers have none, their δ is the main process's, and the ledger is refused
    with workers)."""
    env_cfg, col = cfg["env"], cfg["collector"]
    env = make_env(
        env_cfg["name"],
        seed=cfg["seed"] if seed is None else seed,
        num_envs=col["num_envs"],
        parallel=col["parallel_envs"],
        **env_cfg["kwargs"],
    )
    if env_cfg["normalize_observations"]:
        add_observation_norm(env)
    budget = cfg["algo"]["exploration"]["budget"]
    if with_budget and budget["enabled"]:
        # δ stays at its init through the uniform-random warm-up (no δ step before learning
        # starts); with collector workers the main process's budget sees every frame.
        warmup = col["warmup_frames"]
        # Outermost, so that its window spans every env of the batch.
        env.append_transform(
            CostRecentBudget(
                q_cost_limit=q_cost_limit(cfg),
                gamma=env_cfg["gamma"],
                window=budget["window"],
                lr=budget["lr"],
                delta_init=budget["delta_init"],
                delta_max=budget["delta_max"],
                delta_min=budget["delta_min"],
                parametrization=budget["parametrization"],
                target=budget["target"],
                step_every=budget["step_every"],
                frozen=True,
                unfreeze_after=warmup,
            )
        )
    shield = cfg["algo"]["shield"]
    if with_budget and shield["enabled"] and shield["trigger"] == "ledger":
        rate_start = col["warmup_frames"] if shield["rate_after_warmup"] else 0
        env.append_transform(CollectionBudgetLedger(
            env_cfg["episode_cost_limit"], horizon=env_cfg["horizon"], window=shield["window"],
            rate_start=rate_start))
    return env


class TrainEnvFactory:
    """Picklable train-env constructor for collector workers (one seed per worker; no
    ``CostRecentBudget``: the workers' δ is the main process's)."""

    def __init__(self, cfg: dict[str, Any], seed: int) -> None:
        self.cfg, self.seed = cfg, seed

    def __call__(self) -> TransformedEnv:
        return make_train_env(self.cfg, seed=self.seed, with_budget=False)


def make_eval_env(cfg: dict[str, Any]) -> TransformedEnv:
    """A separate env for deterministic evaluation, one copy per evaluation episode.

    With ``env.normalize_observations`` it carries a frozen normalisation; call
    :func:`sync_observation_norm` (training env → this env) before each evaluation.
    """
    env_cfg = cfg["env"]
    env = make_env(
        env_cfg["name"],
        seed=cfg["seed"] + EVAL_SEED_OFFSET,
        num_envs=cfg["eval"]["episodes"],
        **env_cfg["kwargs"],
    )
    if env_cfg["normalize_observations"]:
        add_observation_norm(env, frozen=True)
    return env


def observation_norm_stats(env: TransformedEnv) -> dict[str, torch.Tensor] | None:
    """``{"loc", "scale"}`` of the env's observation normalisation now (CPU copies), or ``None``."""
    norm = find_observation_norm(env)
    if norm is None:
        return None
    return {
        "loc": norm.loc["observation"].detach().cpu().clone(),
        "scale": norm.scale["observation"].detach().cpu().clone(),
    }


class ForeachSoftUpdate(SoftUpdate):
    """TorchRL's ``SoftUpdate`` (``θ' ← θ' + τ(θ − θ')``) as one ``torch._foreach_lerp_`` call.

    Same values as :class:`~torchrl.objectives.SoftUpdate`, which lerps one TensorDict leaf at
    a time; one fused call over every target leaf takes about 70 % of its time (one thread,
    10 critics of 256x256).

    Examples:
        >>> import torch
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl.objectives.utils import TargetNetUpdater
        >>> issubclass(ForeachSoftUpdate, SoftUpdate)
        True
    """

    def step(self) -> None:
        if not self.initialized:
            super().step()  # raises TorchRL's own error
        sources, targets = [], []
        for param, target in _compat.target_updater_pairs(self):
            if target.requires_grad:
                raise RuntimeError("the target parameter is part of a graph.")
            sources.extend(v.data for v in param.values(True, True))
            targets.extend(v.data for v in target.values(True, True))
        torch._foreach_lerp_(targets, sources, 1 - self.eps)


def make_cost_floor(cfg: dict[str, Any]) -> CollectionCostFloor | None:
    """``algo.cost_floor``'s controller, or ``None`` when it is off."""
    floor = cfg["algo"]["cost_floor"]
    if not floor["enabled"]:
        return None
    options = {k: v for k, v in floor.items() if k != "enabled"}
    return CollectionCostFloor(
        cfg["env"]["episode_cost_limit"], horizon=cfg["env"]["horizon"], **options)


def make_loss(cfg: dict[str, Any], env: TransformedEnv, device: torch.device):
    """Actor, loss (with its value estimator) and the Polyak target updater."""
    algo = cfg["algo"]
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    act_dim = action_spec.shape[-1]
    actor = make_tanh_normal_actor(obs_dim, action_spec, num_cells=algo["hidden"]).to(device)

    def critic():
        return make_quantile_critic(
            obs_dim, act_dim, algo["num_quantiles"], num_cells=algo["hidden"]
        ).to(device)

    common = dict(
        q_cost_limit=q_cost_limit(cfg),
        penalty_coef=algo["penalty_coef"],
        penalty_weight=algo["penalty_weight"],
        multiplier=algo["multiplier"],
        lambda_init=algo["lambda_init"],
        lambda_max=algo["lambda_max"],
        log_lambda_min=algo["log_lambda_min"],
        cost_target_clamp=algo["cost_target_clamp"],
        cost_target_action=algo["cost_target_action"],
        alpha_init=algo["alpha_init"],
        fixed_alpha=algo["fixed_alpha"],
        action_spec=action_spec,
    )
    if algo["loss"] == "sac_lag":
        loss = SACLagLoss(actor, critic(), critic(), **common)
    elif algo["loss"] == "cal":
        common.pop("cost_target_action")  # CAL's cost target uses the reward target's a'
        loss = CALLoss(
            actor,
            critic(),
            critic(),
            num_cost_qvalue_nets=algo["cal"]["num_cost_qvalue_nets"],
            ucb_k=algo["cal"]["ucb_k"],
            **common,
        )
    else:
        loss = TQCCostLoss(
            actor,
            critic(),
            critic(),
            num_qvalue_nets=algo["num_qvalue_nets"],
            num_quantiles=algo["num_quantiles"],
            top_quantiles_to_drop_per_net=algo["top_quantiles_to_drop_per_net"],
            bottom_cost_quantiles_to_drop_per_net=algo["bottom_cost_quantiles_to_drop_per_net"],
            cvar_fraction=algo["cvar_fraction"],
            **common,
        )
    loss = loss.to(device)
    loss.make_value_estimator(gamma=cfg["env"]["gamma"])
    updater = ForeachSoftUpdate(loss, tau=cfg["optim"]["tau"])
    return actor, loss, updater


def make_policy(
    cfg: dict[str, Any], actor, loss, action_spec: TensorSpec | None = None
) -> COXExplorationModule | CudaGraphPolicy | TensorDictSequential:
    """The collection policy (the exploration module; ``mode=none`` is the plain actor).

    It holds the loss without registering it, unless collector workers need the critics in
    its weights; on CUDA with ``optim.cudagraphs`` its collection calls replay a CUDA graph.
    With ``algo.shield.enabled`` an :class:`EpisodeBudgetShield` on ``action_spec`` (the
    env's unbatched action spec) follows it.
    """
    exp = cfg["algo"]["exploration"]
    policy = COXExplorationModule(
        actor,
        loss,
        mode=exp["mode"],
        delta=exp["delta"],
        beta_r=exp["beta_r"],
        beta_c=exp["beta_c"],
        mgda=exp["mgda"],
        rising_step=exp["rising_step"],
        penalty_coef=exp["rectify_coef"],
        rectify=exp["rectify"],
        cap_bound=exp["cap_bound"],
        cap_limit=exp["cap_limit"],
        bounds_std=exp["bounds_std"],
        reward_ub_spread=exp["reward_ub_spread"],
        reward_ub_fraction=exp["reward_ub_fraction"],
        cost_lb_tail=exp["cost_lb_tail"],
        cost_lb_fraction=exp["cost_lb_fraction"],
        # TorchRL's weight sync sends the policy's parameters: workers need the critics there.
        register_critics=cfg["collector"]["workers"] > 0,
        compile=cfg["collector"]["compile_policy"],
    )
    if cfg["optim"]["cudagraphs"] and torch.device(cfg["device"]).type == "cuda":
        policy = cudagraph_policy(policy)
    shield = cfg["algo"]["shield"]
    if shield["enabled"]:
        if action_spec is None:
            raise ValueError(
                "make_policy: algo.shield.enabled=true needs action_spec= (the env's "
                "action_spec_unbatched) for the shield's fallback draws."
            )
        policy = TensorDictSequential(policy, EpisodeBudgetShield(
            action_spec, cfg["env"]["episode_cost_limit"], threshold=shield["threshold"],
            fallback=shield["fallback"], critics=loss, num_candidates=shield["num_candidates"],
            trigger=shield["trigger"], episode_threshold=shield["episode_threshold"]))
    return policy


def make_optimizers(cfg: dict[str, Any], loss) -> dict[str, torch.optim.Optimizer]:
    """One Adam per parameter group: actor, critics (reward + cost), α, λ.

    With ``optim.lr_cost_critic`` set, the cost critics get an Adam of their own
    (``"cost_critic"``), stepped with the reward critics' on every update.

    Fused Adam (one kernel over all tensors of a group): the same update as the default
    per-tensor loop (the CPU default) at about 40 % of its time. Four fused optimisers cost
    the same as one over four named groups, and separate ones keep the per-group schedule
    (``policy_delay``, ``lambda_frozen_updates``) and the checkpoint layout simple.
    """
    optim = cfg["optim"]
    groups = loss.param_groups(
        lr_actor=optim["lr_actor"],
        lr_critic=optim["lr_critic"],
        lr_alpha=optim["lr_alpha"],
        lr_lambda=optim["lr_lambda"],
        lr_cost_critic=optim.get("lr_cost_critic"),
    )
    return {g["name"]: torch.optim.Adam(g["params"], lr=g["lr"], fused=True) for g in groups}

