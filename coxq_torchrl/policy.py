"""Load a trained policy from a run directory, without the loss or the critics."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.modules import ProbabilisticActor

from coxq_torchrl.checkpoints.store import latest_checkpoint, load_checkpoint_state
from coxq_torchrl.modules import make_tanh_normal_actor

__all__ = ["NormalizedObservationPolicy", "load_policy"]

# The checkpoint entries load_policy reads (the actor, or the PPO networks, or an older
# checkpoint's loss state) and the config that rebuilds them.
POLICY_KEYS = ("actor", "config", "loss", "nets")


class NormalizedObservationPolicy(TensorDictModuleBase):
    """An actor applied to ``(observation − loc) / scale``, leaving ``"observation"`` as it is.

    A run with ``env.normalize_observations`` trains its actor on normalised observations;
    this wrapper gives that actor the same (frozen) normalisation in an env that emits raw
    observations, such as one from :func:`~coxq_torchrl.envs.make_env`. The rollout keeps the
    env's raw observation; only the actor's outputs (``action``, ``loc``, ``scale``) are written.

    Args:
        actor: the trained actor (reads ``"observation"``).
        loc: the mean of the observation statistics, shaped like one observation.
        scale: their standard deviation (already floored), same shape.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(2, Bounded(-1.0, 1.0, (1,)), num_cells=[8])
        >>> loc, scale = torch.tensor([1.0, 2.0]), torch.tensor([2.0, 4.0])
        >>> policy = NormalizedObservationPolicy(actor, loc, scale)
        >>> td = policy(TensorDict({"observation": torch.tensor([3.0, 6.0])}, []))
        >>> td["observation"].tolist(), td["action"].shape
        ([3.0, 6.0], torch.Size([1]))
    """

    def __init__(self, actor: TensorDictModuleBase, loc: torch.Tensor, scale: torch.Tensor) -> None:
        super().__init__()
        if loc.shape != scale.shape:
            raise ValueError(
                f"loc and scale must have one shape, got {loc.shape} and {scale.shape}."
            )
        self.actor = actor
        self.register_buffer("loc", loc.clone())
        self.register_buffer("scale", scale.clone())
        self.in_keys = list(actor.in_keys)
        self.out_keys = list(actor.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        inner = tensordict.select(*self.in_keys).copy()
        obs = tensordict.get("observation")
        inner.set("observation", (obs - self.loc.to(obs)) / self.scale.to(obs))
        out = self.actor(inner)
        for key in self.out_keys:
            tensordict.set(key, out.get(key))
        return tensordict


def load_policy(
    run_dir: str | Path, device: str | torch.device = "cpu", env=None
) -> TensorDictModuleBase:
    """The deterministic actor ``tanh(μ(s))`` of a run's newest intact checkpoint.

    The actor is rebuilt from the checkpoint alone (its config, observation size, action spec
    and weights): no env, loss or critic is built. It reads ``"observation"`` and writes
    ``"action"``, so it acts in an env from :func:`~coxq_torchrl.envs.make_env` for the run's
    task; a run trained with ``env.normalize_observations`` gets its checkpointed statistics
    applied by :class:`NormalizedObservationPolicy`. It acts deterministically (the mean
    action) unless a caller asks for another exploration type with
    ``torchrl.envs.utils.set_exploration_type``.

    Args:
        run_dir: a training run directory, or one of its ``checkpoints/frames_N`` directories.
        device: where the actor's parameters go.
        env: only for checkpoints without an ``actor`` entry (an older format, which keeps
            the actor inside the loss's state): an env of the run's task whose specs rebuild
            the loss; built from the saved config when not given.

    Raises:
        FileNotFoundError: no checkpoint under ``run_dir``.
        CheckpointError: every checkpoint is damaged.
        UnsafeCheckpointError: the checkpoint's ``state.pt`` holds objects other than
            tensors and plain data; it is refused unread, so no code from it runs.

    Examples:
        >>> from coxq_torchrl import load_policy  # doctest: +SKIP
        >>> from coxq_torchrl.envs import make_env  # doctest: +SKIP
        >>> policy = load_policy("outputs/2026-12-13/10-00-00")  # doctest: +SKIP
        >>> td = make_env("ToyHazard-v0").rollout(50, policy)  # doctest: +SKIP
    """
    ckpt = latest_checkpoint(run_dir)
    # Only what a policy needs: the simulator state and RNGs (MuJoCo's, NumPy's) stay unbuilt.
    state = load_checkpoint_state(ckpt, keys=POLICY_KEYS)
    saved = state.get("actor")
    device = torch.device(device)
    if "nets" in state:  # the on-policy trainer's PPO networks (CPPO-PID)
        return _actor_from_ppo_nets(state, device)
    if saved is None:
        return _actor_from_loss_state(state, ckpt, device, env)
    actor = make_tanh_normal_actor(
        saved["obs_dim"],
        saved["action_spec"].to(device),
        num_cells=state["config"]["algo"]["hidden"],
    ).to(device)
    actor.load_state_dict(saved["state_dict"])
    actor.eval()
    actor.requires_grad_(False)
    stats = saved.get("obs_norm")
    if stats is not None:
        return NormalizedObservationPolicy(actor, stats["loc"], stats["scale"]).to(device)
    if state["config"]["env"].get("normalize_observations"):
        raise ValueError(
            f"load_policy: {ckpt} was trained with env.normalize_observations=true but holds no "
            f"observation statistics in its 'actor' entry; resume the run once with the current "
            f"version to write them."
        )
    return actor


def _actor_from_ppo_nets(state, device: torch.device) -> TensorDictModuleBase:
    from coxq_torchrl.modules.ppo_networks import make_ppo_networks

    cfg, nets_state = state["config"], state["nets"]
    # The sizes are read off the saved weights (the normaliser's mean, the actor's log-std).
    obs_dim = nets_state["obs_norm.mean"].shape[-1]
    act_dim = nets_state["actor.module.0.module.log_std"].shape[-1]
    ppo = cfg["algo"]["ppo"]
    nets = make_ppo_networks(
        obs_dim, act_dim, num_cells=cfg["algo"]["hidden"], log_std_init=ppo["log_std_init"],
        normalize_observations=ppo["normalize_observations"],
    )
    nets.load_state_dict(nets_state)
    actor = nets.actor.to(device)
    actor.eval()
    actor.requires_grad_(False)
    return actor


def _actor_from_loss_state(state, ckpt: Path, device: torch.device, env) -> ProbabilisticActor:
    from coxq_torchrl.trainers import builders

    cfg = state["config"]
    own_env = env is None
    if own_env:
        from coxq_torchrl.envs import make_env

        env = make_env(cfg["env"]["name"], **cfg["env"]["kwargs"])
    try:
        actor, loss, _ = builders.make_loss(cfg, env, device)
    finally:
        if own_env:
            env.close()
    # The actor's parameters are the loss's actor_network_params (shared storage).
    loss.load_state_dict(state["loss"])
    actor.eval()
    actor.requires_grad_(False)
    return actor

