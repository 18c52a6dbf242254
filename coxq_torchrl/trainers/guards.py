"""Divergence guards: training stops, loudly, at the first non-finite number.

A NaN reward or cost poisons every critic within a few updates, and a NaN critic makes the
agent look perfectly safe (a NaN cost sums to nothing in a plot). So the trainer checks, once
per update, that every loss term and every gradient is finite, and stops with
:class:`TrainingDiverged` naming the term, the frame and the last good checkpoint. Non-finite
env outputs are caught earlier, by :class:`~coxq_torchrl.transforms.CostSignal`
(:class:`~coxq_torchrl.transforms.NonFiniteSignalError`); :func:`collection_error` adds the
frame to that error, and :func:`evaluation_error` adds the evaluation and its frame when the
evaluation env emits one.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase

from coxq_torchrl.transforms.cost_signal import NonFiniteSignalError

__all__ = ["TrainingDiverged", "check_update", "collection_error", "evaluation_error"]


class TrainingDiverged(RuntimeError):
    """A non-finite number reached the learner; nothing after it was trained or saved."""


def _last_good(checkpoint: Path | None) -> str:
    if checkpoint is None:
        return "no checkpoint was written before it"
    return f"the last good checkpoint is {checkpoint}"


def check_update(
    loss_out: TensorDictBase,
    optimizers: dict[str, torch.optim.Optimizer],
    *,
    frame: int,
    update: int,
    last_checkpoint: Path | None,
) -> None:
    """Raise :class:`TrainingDiverged` if a loss term or a gradient is not finite.

    Call it after ``backward()`` and before the optimizers step, so a bad update is never
    applied. One reduction per check when all is well.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> out = TensorDict({"loss_actor": torch.tensor(1.0), "loss_qvalue": torch.tensor(
        ...     float("nan"))})
        >>> try:
        ...     check_update(out, {}, frame=120, update=7, last_checkpoint=None)
        ... except TrainingDiverged as err:
        ...     print(str(err).split(";")[0])
        loss term 'loss_qvalue' is nan at frame 120 (update 8)
    """
    terms = {k: v for k, v in loss_out.items() if k.startswith("loss_")}
    if terms and not bool(torch.isfinite(torch.stack([v.detach().sum() for v in terms.values()]))
                          .all()):
        for name, value in terms.items():
            if not bool(torch.isfinite(value).all()):
                raise TrainingDiverged(
                    f"loss term {name!r} is {value.detach().sum().item()} at frame {frame} "
                    f"(update {update + 1}); training stopped before applying it, "
                    f"{_last_good(last_checkpoint)}."
                )
    grads = [
        (group, p.grad)
        for group, opt in optimizers.items()
        for pg in opt.param_groups
        for p in pg["params"]
        if p.grad is not None
    ]
    if not grads:
        return
    norms = torch._foreach_norm([g for _, g in grads])
    if bool(torch.isfinite(torch.stack(norms)).all()):
        return
    for (group, _), norm in zip(grads, norms, strict=True):
        if not bool(torch.isfinite(norm)):
            raise TrainingDiverged(
                f"a gradient of the {group!r} parameters is not finite at frame {frame} "
                f"(update {update + 1}; the loss terms are finite); training stopped before "
                f"applying it, {_last_good(last_checkpoint)}."
            )


def collection_error(
    err: NonFiniteSignalError,
    *,
    frames_before: int,
    frames_per_batch: int,
    num_envs: int,
    last_checkpoint: Path | None,
) -> TrainingDiverged:
    """The env layer's non-finite-output error, with the frame it happened at.

    With one step of every env per collector batch (``frames_per_batch == num_envs``, the
    usual setting) the frame is exact; otherwise the batch's range of frames is given.
    """
    if frames_per_batch == num_envs and err.env_index is not None:
        index = err.env_index if isinstance(err.env_index, int) else err.env_index[0]
        where = f"at frame {frames_before + index + 1}"
    else:
        where = f"in frames {frames_before + 1}-{frames_before + frames_per_batch}"
    return TrainingDiverged(f"{err} ({where}); training stopped, {_last_good(last_checkpoint)}.")


def evaluation_error(
    err: NonFiniteSignalError,
    *,
    evaluation: int,
    frame: int,
    last_checkpoint: Path | None,
) -> TrainingDiverged:
    """The evaluation env's non-finite-output error, naming the evaluation and its frame.

    ``evaluation`` counts from 1; ``frame`` is the training frame the evaluation ran at. The
    env index in ``err`` is the evaluation episode (one eval-env copy per episode) and its
    episode step is the step within that episode.

    Examples:
        >>> err = NonFiniteSignalError("non-finite cost 'cost' (nan) in the step output at env "
        ...                            "index 1, episode step 20", "cost", 1)
        >>> print(evaluation_error(err, evaluation=2, frame=80, last_checkpoint=None))
        ... # doctest: +NORMALIZE_WHITESPACE
        non-finite cost 'cost' (nan) in the step output at env index 1, episode step 20
        (evaluation 2 at frame 80, in the evaluation env: env index 1 is its episode 2);
        training stopped, no checkpoint was written before it.
    """
    episode = ""
    if err.env_index is not None:
        index = err.env_index if isinstance(err.env_index, int) else err.env_index[0]
        episode = f": env index {index} is its episode {index + 1}"
    return TrainingDiverged(
        f"{err} (evaluation {evaluation} at frame {frame}, in the evaluation env{episode}); "
        f"training stopped, {_last_good(last_checkpoint)}."
    )
