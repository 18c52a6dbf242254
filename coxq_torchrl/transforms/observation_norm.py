"""Running observation normalisation shared by collection, training and evaluation.

The authors' velocity runs normalise observations with running statistics (mean and standard
deviation of every observation collected so far), and their networks normalise at use time with
the *current* statistics, for collection and for every replayed batch alike. Here TorchRL's
:class:`~torchrl.envs.transforms.VecNormV2` keeps the statistics on the training env (updated
from the collected observations, in its state dict, so checkpoints carry them), the raw
observation is stored beside the normalised one, and :class:`RenormalizeObservation` recomputes
the normalised entry of each replayed batch from the raw one with the statistics of that moment.
So the actor, the critics of the loss and the exploration module's critic inputs all see one
normalisation. The evaluation env carries a frozen ``VecNormV2`` that
:func:`sync_observation_norm` points at the training statistics before each evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.transforms import RenameTransform, Transform, VecNormV2

__all__ = [
    "OBSERVATION_KEY",
    "RAW_OBSERVATION_KEY",
    "RenormalizeObservation",
    "add_observation_norm",
    "find_observation_norm",
    "stored_keys",
    "sync_observation_norm",
]

OBSERVATION_KEY = "observation"
RAW_OBSERVATION_KEY = "observation_raw"
# Floor of the standard deviation: a constant observation dimension maps to 0, not to NaN.
STD_FLOOR = 1e-6


def add_observation_norm(env: TransformedEnv, *, frozen: bool = False) -> VecNormV2:
    """Append the raw copy and the running normalisation of ``"observation"`` to ``env``.

    The statistics are exact running moments (``decay=1``) over every observation the env
    emits (reset and step outputs), pooled over the batch of env copies
    (``reduce_batch_dims=True``). ``frozen`` (the evaluation env) never updates them.

    Returns the ``VecNormV2`` transform.

    Examples:
        >>> import torch
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("ToyHazard-v0", num_envs=2, seed=0)
        >>> norm = add_observation_norm(env)
        >>> td = env.rollout(3)
        >>> # Exact moments of every observation emitted: 2 resets + 3 steps of 2 envs.
        >>> seen = torch.cat([td["observation_raw"][:, :1], td["next", "observation_raw"]], 1)
        >>> seen.shape[:2], torch.allclose(norm.loc["observation"], seen.flatten(0, 1).mean(0))
        (torch.Size([2, 4]), True)
        >>> sorted(k for k in td.keys() if k.startswith("observation"))
        ['observation', 'observation_raw']
    """
    env.append_transform(
        RenameTransform([OBSERVATION_KEY], [RAW_OBSERVATION_KEY], create_copy=True)
    )
    norm = VecNormV2(
        in_keys=[OBSERVATION_KEY], decay=1.0, reduce_batch_dims=True, eps=STD_FLOOR
    )
    env.append_transform(norm)
    if frozen:
        norm.freeze()
    return norm


def find_observation_norm(env: EnvBase | None) -> VecNormV2 | None:
    """The ``VecNormV2`` of a transformed env, or ``None``."""
    transform = getattr(env, "transform", None)
    if transform is None:
        return None
    for t in transform:
        if isinstance(t, VecNormV2):
            return t
    return None


def sync_observation_norm(source: EnvBase, target: EnvBase) -> None:
    """Give ``target``'s (frozen) normalisation the current statistics of ``source``'s."""
    src, dst = find_observation_norm(source), find_observation_norm(target)
    if src is None and dst is None:
        return
    if src is None or dst is None:
        raise ValueError(
            "sync_observation_norm: only one of the two envs normalises observations; build "
            "both with the same env.normalize_observations."
        )
    dst.load_state_dict(src.state_dict())
    dst.freeze()


def stored_keys(keys: Sequence[NestedKey], env: EnvBase) -> list[NestedKey]:
    """What the replay buffer stores of ``keys``: raw instead of normalised observations."""
    if find_observation_norm(env) is None:
        return list(keys)
    swap = {
        OBSERVATION_KEY: RAW_OBSERVATION_KEY,
        ("next", OBSERVATION_KEY): ("next", RAW_OBSERVATION_KEY),
    }
    return [swap.get(k, k) for k in keys]


class RenormalizeObservation(Transform):
    """Replay-buffer transform: ``observation = (observation_raw − μ) / σ`` with live stats.

    ``μ`` and ``σ`` are read from ``source`` (the training env's ``VecNormV2``) at every call, so
    every replayed batch is normalised with the statistics of the moment it is used, as the
    collection policy is. Applies to the root and ``"next"`` observations.

    Args:
        source: the ``VecNormV2`` that holds the statistics.

    Examples:
        >>> from tensordict import TensorDict
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("ToyHazard-v0", seed=0)
        >>> norm = add_observation_norm(env)
        >>> td = env.rollout(4)
        >>> stored = td.exclude("observation", ("next", "observation"))
        >>> out = RenormalizeObservation(norm)(stored)
        >>> loc, scale = norm.loc["observation"], norm.scale["observation"]
        >>> expected = (td["next", "observation_raw"] - loc) / scale
        >>> bool((out["next", "observation"] - expected).abs().max() < 1e-6)
        True
    """

    def __init__(self, source: VecNormV2) -> None:
        if not isinstance(source, VecNormV2):
            raise TypeError(f"source must be a VecNormV2, got {type(source).__name__}.")
        super().__init__(
            in_keys=[RAW_OBSERVATION_KEY, ("next", RAW_OBSERVATION_KEY)],
            out_keys=[OBSERVATION_KEY, ("next", OBSERVATION_KEY)],
        )
        # Not a submodule: the env owns the statistics (and checkpoints them).
        self.__dict__["_source"] = source

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc = self._source.loc[OBSERVATION_KEY]
        scale = self._source.scale[OBSERVATION_KEY]
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            raw = tensordict.get(in_key, None)
            if raw is None:
                raise KeyError(
                    f"RenormalizeObservation: the replayed batch has no {in_key!r} entry; store "
                    f"the raw observations (see stored_keys)."
                )
            tensordict.set(out_key, (raw - loc.to(raw)) / scale.to(raw))
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(source={type(self._source).__name__})"
