"""How much memory a run needs at least, worked out from its config before anything is built.

A size the schema's types allow (``frames=10**12``, ``algo.hidden=[50000,50000]``,
``algo.num_quantiles=20000``, ``eval.episodes=10**9``) would otherwise fail late: the replay
storage allocates its whole capacity at the first write, after the warm-up; networks, the
quantile loss and the evaluation's rollout when they are first built or run. The estimate
counts only what must be held (no activations, no allocator slack, no Python objects), so it
is a lower bound: a config refused by :func:`check_memory` cannot run on this machine, one
accepted may still need more.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coxq_torchrl.configs.section import ConfigError
from coxq_torchrl.kernels import enabled as kernels_enabled

__all__ = [
    "EnvSizes",
    "MemoryEstimate",
    "estimate_memory",
    "check_memory",
    "env_sizes",
    "machine_memory_bytes",
    "mlp_parameters",
]

FLOAT_BYTES = 4  # every network, optimiser state and stored float entry is float32
GIB = 2**30
# Per trainable parameter: its value, its gradient and Adam's two moments.
_PER_TRAINABLE = 4


@dataclass(frozen=True)
class EnvSizes:
    """What the estimate reads from a task's specs.

    Attributes:
        obs_dim: size of the ``"observation"`` vector.
        action_dim: size of the action vector.
        transition_bytes: bytes of one stored transition: the entries the off-policy losses
            read (``observation``, ``action`` and ``next``'s ``observation``, ``reward``,
            ``cost``, ``done``, ``terminated``), at their specs' dtypes.
    """

    obs_dim: int
    action_dim: int
    transition_bytes: int

    @classmethod
    def from_env(cls, env: Any) -> EnvSizes:
        """The sizes of an un-batched env built by :func:`~coxq_torchrl.envs.make_env`."""
        obs = env.observation_spec["observation"]
        act = env.action_spec_unbatched
        entries = [
            obs, obs, act, env.reward_spec, env.observation_spec["cost"],
            env.full_done_spec["done"], env.full_done_spec["terminated"],
        ]
        nbytes = sum(s.shape.numel() * s.dtype.itemsize for s in entries)
        return cls(obs.shape[-1], act.shape[-1], int(nbytes))

    @classmethod
    def lower_bound(cls) -> EnvSizes:
        """A 1-d float32 observation and action (for a task not built while validating)."""
        return cls(1, 1, 2 * 4 + 4 + 4 + 4 + 1 + 1)


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a run holds at least (see :func:`estimate_memory`)."""

    replay: int
    collector: int
    evaluation: int
    networks: int
    quantile_loss: int
    replay_on_disk: bool

    @property
    def in_memory(self) -> int:
        """Everything held in memory at once: the replay too unless it is memory-mapped."""
        held = self.collector + self.evaluation + self.networks + self.quantile_loss
        return held + (0 if self.replay_on_disk else self.replay)


def mlp_parameters(in_features: int, hidden: Sequence[int], out_features: int) -> int:
    """Weights and biases of a fully connected network ``in -> hidden... -> out``.

    Examples:
        >>> mlp_parameters(6, [64, 64], 4)  # 6*64+64 + 64*64+64 + 64*4+4
        4868
    """
    sizes = [in_features, *hidden, out_features]
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=False))


def _network_bytes(cfg: Mapping[str, Any], sizes: EnvSizes) -> tuple[int, int]:
    """(networks, quantile loss) bytes: the trainable networks with gradients and Adam's
    moments, the target critics, and the pairwise tensors of the quantile-Huber loss."""
    algo, hidden = cfg["algo"], cfg["algo"]["hidden"]
    obs, act = sizes.obs_dim, sizes.action_dim
    if algo["loss"] == "cppo_pid":
        # Gaussian actor (mean head + one log-std per action) and two state-value critics.
        actor = mlp_parameters(obs, hidden, act) + act
        trainable = actor + 2 * mlp_parameters(obs, hidden, 1)
        return _PER_TRAINABLE * trainable * FLOAT_BYTES, 0
    nets, m = algo["num_qvalue_nets"], algo["num_quantiles"]
    cost_nets = algo["cal"]["num_cost_qvalue_nets"] if algo["loss"] == "cal" else nets
    critic = mlp_parameters(obs + act, hidden, m)
    critics = (nets + cost_nets) * critic
    actor = mlp_parameters(obs, hidden, 2 * act)  # tanh-normal: loc and scale per action
    networks = (_PER_TRAINABLE * (actor + critics) + critics) * FLOAT_BYTES  # + targets
    loss = 0
    if algo["loss"] == "tqc_cost":
        batch = cfg["optim"]["batch_size"]
        for drop in (algo["top_quantiles_to_drop_per_net"],
                     algo["bottom_cost_quantiles_to_drop_per_net"]):
            kept = nets * (m - drop)  # reward: the top atoms dropped, cost: the bottom
            if kernels_enabled():
                # The closed form keeps, per sample, the sorted kept atoms with their prefix
                # sums and, per prediction, three searched edges with their sums: float64
                # work arrays of about 4 x kept + 12 x nets x m numbers.
                loss += batch * (4 * kept + 12 * nets * m) * 8
            else:
                # The pairwise reference compares every critic's m quantiles with every kept
                # target atom: a batch x nets x m x kept float32 tensor.
                loss += batch * nets * m * kept * FLOAT_BYTES
    return networks, loss


def estimate_memory(cfg: Mapping[str, Any], sizes: EnvSizes) -> MemoryEstimate:
    """The least memory a validated config needs, from its sizes and the task's specs.

    * replay: capacity (``replay.size``, null: ``frames``) x ``sizes.transition_bytes``
      (none for ``algo.loss=cppo_pid``, which keeps no buffer);
    * collector: one collected batch, ``collector.frames_per_batch`` transitions;
    * evaluation: ``eval.episodes`` copies rolled out for ``env.horizon`` steps at once,
      every step kept (none with ``eval.every_frames=0``);
    * networks: actor and critics (``num_qvalue_nets`` per signal, ``algo.cal``'s cost
      ensemble for CAL) with their gradients and Adam's two moments, plus the target
      critics, all float32;
    * quantile loss (``algo.loss=tqc_cost``), per signal with ``kept = N x (M - dropped per
      net)`` target atoms: the closed form's float64 work arrays, ``batch x (4 kept + 12 N M)``
      numbers, or with the kernels off (:func:`coxq_torchrl.kernels.enabled`) the pairwise
      reference's ``batch x N x M x kept`` float32 tensor.

    Examples (ToyHazard's 6-d observation, 2-d action, 66-byte transitions):
        >>> cfg = {"frames": 1000, "replay": {"size": None, "memmap": False},
        ...        "collector": {"frames_per_batch": 4},
        ...        "eval": {"every_frames": 100, "episodes": 2},
        ...        "env": {"horizon": 50}, "optim": {"batch_size": 8},
        ...        "algo": {"loss": "tqc_cost", "hidden": [4], "num_qvalue_nets": 2,
        ...                 "num_quantiles": 3, "top_quantiles_to_drop_per_net": 1,
        ...                 "bottom_cost_quantiles_to_drop_per_net": 0}}
        >>> est = estimate_memory(cfg, EnvSizes(6, 2, 66))
        >>> est.replay, est.collector, est.evaluation  # 1000, 4 and 2 * 50 transitions
        (66000, 264, 6600)
        >>> # actor 6*4+4 + 4*4+4 = 48, critic 8*4+4 + 4*3+3 = 51 (x4 nets = 204);
        >>> # 4 * (48 + 204) + 204 targets = 1212 floats
        >>> est.networks // 4
        1212
        >>> # closed form, float64: reward 8*(4*4 + 12*6) + cost 8*(4*6 + 12*6) = 704 + 768
        >>> est.quantile_loss // 8
        1472
        >>> from coxq_torchrl.kernels import use_kernels
        >>> with use_kernels(False):  # pairwise: reward 8*2*3*(2*2) + cost 8*2*3*(2*3) floats
        ...     estimate_memory(cfg, EnvSizes(6, 2, 66)).quantile_loss // 4
        480
    """
    on_policy = cfg["algo"]["loss"] == "cppo_pid"
    capacity = cfg["replay"]["size"] or cfg["frames"]
    per = sizes.transition_bytes
    evaluation = 0
    if cfg["eval"]["every_frames"]:
        evaluation = cfg["eval"]["episodes"] * cfg["env"]["horizon"] * per
    networks, loss = _network_bytes(cfg, sizes)
    return MemoryEstimate(
        replay=0 if on_policy else capacity * per,
        collector=cfg["collector"]["frames_per_batch"] * per,
        evaluation=evaluation,
        networks=networks,
        quantile_loss=loss,
        replay_on_disk=bool(cfg["replay"]["memmap"]) and not on_policy,
    )


def machine_memory_bytes() -> int:
    """The machine's physical memory (``SC_PAGE_SIZE * SC_PHYS_PAGES``)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _gpu_memory_bytes(device: str) -> int | None:
    import torch

    if not torch.cuda.is_available():
        return None
    return torch.cuda.get_device_properties(torch.device(device)).total_memory


@functools.lru_cache(maxsize=64)
def _built_sizes(name: str, kwargs_json: str) -> EnvSizes:
    from coxq_torchrl.envs import make_env

    env = make_env(name, **json.loads(kwargs_json))
    try:
        return EnvSizes.from_env(env)
    finally:
        env.close()


def env_sizes(name: str, kwargs: Mapping[str, Any]) -> EnvSizes:
    """The task's sizes from the specs of one un-batched copy on the CPU, for a task that
    builds in milliseconds (``TaskInfo.cheap_build``; cached per task and kwargs), else
    :meth:`EnvSizes.lower_bound`."""
    from coxq_torchrl.envs import get_task

    if not get_task(name).cheap_build:
        return EnvSizes.lower_bound()
    return _built_sizes(name, json.dumps(dict(kwargs), sort_keys=True))


def _gib(n: int) -> str:
    gib = n / GIB
    return f"{gib:,.0f} GiB" if gib >= 100 else f"{gib:.3g} GiB"


def _refuse_if_over(parts: dict[str, tuple[int, str]], have: int, where: str) -> None:
    """A ConfigError naming the parts, largest first, if together they exceed ``have``."""
    need = sum(n for n, _ in parts.values())
    if need <= have:
        return
    shown = "; ".join(f"{name} {_gib(n)} ({keys})" for name, (n, keys) in
                      sorted(parts.items(), key=lambda kv: -kv[1][0]) if n)
    largest = max(parts, key=lambda k: parts[k][0])
    hint = ", or keep it on disk with replay.memmap=true" if largest == "replay" else ""
    raise ConfigError(
        f"the run needs at least {_gib(need)} of memory, {where} has {_gib(have)}: {shown}. "
        f"The largest part is the {largest}: lower its keys{hint}."
    )


def _free_disk(path: Path) -> tuple[Path, int]:
    """Free bytes on the file system of ``path`` (or of its nearest existing parent)."""
    path = path.resolve()
    while not path.exists():
        path = path.parent
    return path, shutil.disk_usage(path).free


def check_memory(
    cfg: Mapping[str, Any], sizes: EnvSizes | None = None, *, run_dir: str | Path | None = None
) -> MemoryEstimate:
    """Refuse a validated config whose :func:`estimate_memory` exceeds what the machine has.

    In memory: the total against the machine's physical memory (with ``device=cuda``, the
    networks, the quantile loss and the replay, which lives on the device, against the GPU's).
    With ``replay.memmap=true`` the replay against the free disk of ``run_dir`` (default: the
    working directory, under which hydra puts its run directories).

    Raises:
        ConfigError: the estimate in GiB, what the machine has, and the keys that set it.
    """
    sizes = sizes or env_sizes(cfg["env"]["name"], cfg["env"]["kwargs"])
    est = estimate_memory(cfg, sizes)
    per = sizes.transition_bytes
    parts = {
        "replay": (est.replay, f"replay.size or frames x {per} bytes per transition"),
        "collector batch": (est.collector, f"collector.frames_per_batch x {per} bytes"),
        "evaluation": (est.evaluation, f"eval.episodes x env.horizon steps x {per} bytes"),
        "networks": (est.networks, "algo.hidden, algo.num_qvalue_nets, algo.num_quantiles; "
                                   "with gradients, Adam moments and target critics"),
        "quantile loss": (est.quantile_loss, "optim.batch_size, algo.num_qvalue_nets, "
                                            "algo.num_quantiles"),
    }
    device = str(cfg["device"])
    gpu = _gpu_memory_bytes(device) if device.startswith("cuda") else None
    on_gpu = {"networks", "quantile loss"} | (set() if est.replay_on_disk else {"replay"})
    if gpu is not None:
        _refuse_if_over({k: parts[k] for k in on_gpu}, gpu, device)
    in_host = {k: v for k, v in parts.items()
               if not (est.replay_on_disk and k == "replay") and (gpu is None or k not in on_gpu)}
    _refuse_if_over(in_host, machine_memory_bytes(), "this machine")
    if est.replay_on_disk:
        where, free = _free_disk(Path(run_dir) if run_dir is not None else Path.cwd())
        if est.replay > free:
            raise ConfigError(
                f"replay.memmap=true: the replay needs at least {_gib(est.replay)} on disk "
                f"(replay.size or frames x {per} bytes per transition), {where} has "
                f"{_gib(free)} free; lower replay.size."
            )
    return est
