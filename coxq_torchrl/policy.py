"""Load a trained policy from a run directory, without the loss or the critics."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from coxq_torchrl.checkpoints.store import CheckpointError, latest_checkpoint, load_checkpoint_state
from coxq_torchrl.modules import make_tanh_normal_actor
from coxq_torchrl.modules.ppo_networks import make_ppo_networks

__all__ = ["NormalizedObservationPolicy", "actor_entry", "load_policy"]

# The checkpoint entries load_policy reads: the actor (or the on-policy trainer's PPO networks,
# which hold the actor and its observation normaliser) and the config that rebuilds it.
POLICY_KEYS = ("actor", "config", "nets")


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


def actor_entry(
    actor: TensorDictModuleBase,
    obs_dim: int,
    action_spec,
    obs_norm: dict[str, torch.Tensor] | None = None,
) -> dict:
    """The checkpoint's ``actor`` entry, what :func:`load_policy` rebuilds the actor from.

    Args:
        actor: the actor of :func:`~coxq_torchrl.modules.make_tanh_normal_actor` (its weights
            are stored).
        obs_dim: the size of one observation.
        action_spec: the unbatched action spec (stored on CPU).
        obs_norm: ``{"loc", "scale"}`` of the observation normalisation the actor was trained
            behind, or ``None`` (the actor reads raw observations).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(2, Bounded(-1.0, 1.0, (1,)), num_cells=[8])
        >>> sorted(actor_entry(actor, 2, Bounded(-1.0, 1.0, (1,))))
        ['action_spec', 'obs_dim', 'obs_norm', 'state_dict']
    """
    return {
        "state_dict": actor.state_dict(),
        "obs_dim": int(obs_dim),
        "action_spec": action_spec.cpu(),
        "obs_norm": obs_norm,
    }


def load_policy(run_dir: str | Path, device: str | torch.device = "cpu") -> TensorDictModuleBase:
    """The deterministic actor ``tanh(μ(s))`` of a run's newest intact checkpoint.

    The actor alone is rebuilt: the network from the checkpoint's config, observation size and
    action spec, and only its weights read from the checkpoint (its ``actor`` entry; the
    on-policy trainer's ``nets`` for CPPO-PID). No env, loss or critic is built, and the
    critics', optimisers' and simulator's entries of ``state.pt`` are never decoded. It reads
    ``"observation"`` and writes ``"action"``, so it acts in an env from
    :func:`~coxq_torchrl.envs.make_env` for the run's task; a run trained with
    ``env.normalize_observations`` gets its checkpointed statistics applied by
    :class:`NormalizedObservationPolicy`. It acts deterministically (the mean action) unless a
    caller asks for another exploration type with ``torchrl.envs.utils.set_exploration_type``.

    Args:
        run_dir: a training run directory, or one of its ``checkpoints/frames_N`` directories.
        device: where the actor's parameters go.

    Raises:
        FileNotFoundError: no checkpoint under ``run_dir``.
        CheckpointError: every checkpoint is damaged, or the checkpoint holds no actor.
        UnsafeCheckpointError: the checkpoint's ``state.pt`` holds objects other than
            tensors and plain data; it is refused unread, so no code from it runs.

    Examples:
        >>> from coxq_torchrl import load_policy  # doctest: +SKIP
        >>> from coxq_torchrl.envs import make_env  # doctest: +SKIP
        >>> policy = load_policy("outputs/2026-12-13/10-00-00")  # doctest: +SKIP
        >>> td = make_env("ToyHazard-v0").rollout(50, policy)  # doctest: +SKIP
    """
    ckpt = latest_checkpoint(run_dir)
    # Only what a policy needs: the critics, optimisers, simulator state and RNGs stay unread.
    state = load_checkpoint_state(ckpt, keys=POLICY_KEYS)
    device = torch.device(device)
    if "nets" in state:  # the on-policy trainer's PPO networks (CPPO-PID)
        return _actor_from_ppo_nets(state, device)
    saved = state.get("actor")
    if saved is None:
        raise CheckpointError(
            f"{ckpt}: its state.pt holds neither an 'actor' nor a 'nets' entry, so no policy "
            f"can be rebuilt from it (checkpoints of coxq_torchrl's trainers hold one)."
        )
    actor = make_tanh_normal_actor(
        saved["obs_dim"],
        # A copy: the loaded tensors map the checkpoint's file, which may be pruned later.
        saved["action_spec"].to(device).clone(),
        num_cells=state["config"]["algo"]["hidden"],
    ).to(device)
    actor.load_state_dict(saved["state_dict"])
    actor.eval()
    actor.requires_grad_(False)
    stats = saved["obs_norm"]
    if stats is not None:
        return NormalizedObservationPolicy(actor, stats["loc"], stats["scale"]).to(device)
    return actor


def _actor_from_ppo_nets(state, device: torch.device) -> TensorDictModuleBase:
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
