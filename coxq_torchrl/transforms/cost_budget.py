"""``CostRecentBudget``: adapt the exploration radius δ to the recent collection cost."""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.limits import rejects_cost_limit
from coxq_torchrl.transforms.cost_signal import transition_costs
from coxq_torchrl.transforms.delta_adaptation import ADAM_BETAS, ADAM_EPS, DeltaAdaptation

__all__ = ["CostRecentBudget"]


class CostRecentBudget(DeltaAdaptation, Transform):
    """Adapt the exploration radius δ to the cost of the most recently collected transitions.

    COX-Q's exploration shifts the policy mean within a Mahalanobis ball of radius δ
    (docs/ALGORITHM.md, "Macro-adaptation of δ"). This transform sets that radius from the
    agent's recent behaviour: it keeps the costs of the last ``window`` transitions collected
    from the env it is attached to (all members of a batch together), turns their mean into a
    recent cost on the Q scale,

        c̄ = mean(costs in the window) / (1 − γ),

    and takes Adam steps that minimise

        L = δ · (c̄ − d*),   d* = ``target`` (default: ``q_cost_limit``),

    either on log δ (``parametrization="log"``, the velocity setting: ∂L/∂log δ = δ (c̄ − d*))
    or on δ itself (``"linear"``, the navigation setting: ∂L/∂δ = c̄ − d*). So δ grows while
    recent collection is under budget (c̄ < d*: the agent may explore further) and shrinks when it
    is over. After each step δ is clamped to ``[delta_min, delta_max]``. Note the sign: the
    paper's text writes this objective with the opposite sign, but the authors' code and the
    behaviour the paper describes ("safe zones use the full budget, unsafe zones stay
    conservative") follow the one used here.

    Each env step of a batch of ``B`` envs collects ``B`` transitions: their ``B`` costs are
    pushed into the window first (in the flattened batch order), then one Adam step per
    ``step_every`` collected transitions is taken (by default one per transition), all with the
    same c̄. A step whose input carries a partial-step mask (``"_step"``) only counts the envs
    that moved. Before any cost has been seen c̄ is undefined and δ is left alone.

    **δ moves only while collecting for training.** The transform is created ``frozen``: δ and
    the Adam state stay put (the window still records costs, so :attr:`recent_cost` stays a
    live diagnostic and adaptation resumes from an up-to-date window), so a spec check or a
    demo rollout does not move δ. What starts the adaptation is explicit, one of:

    - ``unfreeze_after=N``: the transform unfreezes itself and adapts δ for every collected
      transition after the ``N``-th (``0``: from the first). This is how the trainer keeps δ
      at ``delta_init`` during its ``N`` uniform-random warm-up transitions (the authors take
      no δ step before learning starts);
    - :func:`~coxq_torchrl.collectors.make_collector` with ``budget=``: a budget with no
      schedule of its own is set to start when the collector's ``init_random_frames`` end
      (:meth:`unfreeze_after_next`);
    - :meth:`unfreeze`, called by the training loop itself.

    A budget that is frozen with none of these (and not frozen on purpose with :meth:`freeze`)
    never adapts; after ``max(window, 1000)`` collected transitions it says so once, with a
    :class:`FrozenBudgetWarning` naming these fixes. :meth:`freeze` stops adapting on purpose
    and cancels ``unfreeze_after`` (no warning). The schedule (frozen or not,
    ``unfreeze_after``) and the count of collected transitions are state (checkpointed), so a
    resumed run adapts, or unfreezes, at the same transition as the uninterrupted one.

    **How the defaults scale with the run.** While the sign of ``c̄ − d*`` stays put, Adam moves
    log δ by about ``lr`` per step, i.e. δ by a factor ``exp(lr · n)`` over ``n`` steps: with
    the default ``lr = 1e-4`` going from ``e`` to the cap 6 takes about 7.9k transitions and
    halving δ about 6.9k. The default ``window = 2560`` is about 2.5 episodes of a 1000-step
    task. Both are the authors' velocity settings for 1M-frame runs; for a run ``k`` times
    shorter, scale ``lr`` by about ``k`` (the same number of e-folds over the run) and keep the
    window at a few episodes of all env copies (e.g. the toy preset: ``lr = 3e-3``,
    ``window = 500`` for 4000 frames).

    The current δ is written as ``delta_key`` (float32, shaped like the cost, i.e. like the
    reward: ``batch + (1,)``) into every reset output (the current value) and every step output
    (the value after that step's updates), and declared in the observation spec, so collectors
    store it with the data and the exploration module can read it from the root tensordict.

    State (registered buffers, so ``state_dict()``/``load_state_dict()`` checkpoint it whole): the
    ring buffer of costs, its fill count and next write position, log δ, Adam's first and second
    moments and step count (``torch.optim.Adam``'s state for the 0-dim parameter), the number
    of transitions collected, whether it is frozen and ``unfreeze_after`` (``-1``: none).
    :meth:`clone` gives an independent copy of that state.

    **Where to put it.** On the *training* env only (an evaluation env would mix evaluation
    costs into the budget, or, with a separate instance, adapt a δ nobody uses), after
    :class:`CostSignal` (it needs the canonical ``"cost"`` entry). For a ``SerialEnv`` or
    ``ParallelEnv`` of copies, append it to the *outer* ``TransformedEnv`` (as
    ``env.append_transform`` does on what :func:`~coxq_torchrl.envs.make_env` returns): it then
    runs in the main process and its window spans all envs. Inside each worker it would keep a
    separate window and δ per copy. For a multi-process collector, attach it to no worker env
    and pass it to :func:`~coxq_torchrl.collectors.make_collector` (``budget=``): the main process
    then adapts it from every collected batch and the policy receives δ with its weights. Both
    ways go through the same update, :meth:`observe`. It does not act on stored data
    (``forward`` raises).

    Args:
        q_cost_limit: ``d``, the budget on the Q scale (``(D / T) / (1 − γ)``), ``>= 0``; not
            the episodic limit ``D`` (``get_task(name).q_cost_limit`` is a task's ``d``; the
            old name ``cost_limit=`` raises :class:`~coxq_torchrl.limits.RenamedKeywordError`).
        gamma: the discount γ used for the Q scale, in ``[0, 1)``.
        window: ``W``, how many of the latest transitions the recent cost averages, ``>= 1``.
            Defaults to 2560.
        lr: Adam's learning rate on log δ (or δ), ``> 0``. Defaults to ``1e-4``.
        delta_init: the initial δ, in ``[delta_min, delta_max]`` and ``> 0``. Defaults to ``e``.
        delta_max: the cap δ̄, ``> 0``. Defaults to 6.
        delta_min: the lower clamp, in ``[0, delta_max)``; ``> 0`` for ``"linear"``.
            Defaults to 0 (no lower clamp on log δ).
        parametrization: ``"log"`` (default: Adam on log δ) or ``"linear"`` (Adam on δ).
        target: ``d*``, what c̄ is compared with, ``>= 0``; ``None`` (default) uses
            ``q_cost_limit``.
        step_every: one Adam step per this many collected transitions, ``>= 1``. Defaults to 1.
        frozen: start frozen (see above). Defaults to ``True``.
        unfreeze_after: unfreeze by itself after this many collected transitions (``>= 0``);
            ``None`` (default) waits for :meth:`unfreeze` or ``make_collector(budget=)``.
        cost_key: the per-step cost entry read from the step output. Defaults to ``"cost"``.
        delta_key: where δ is written. Defaults to ``"cox_delta"``.
        betas: Adam's ``(β1, β2)``, each in ``[0, 1)``. Defaults to ``(0.9, 0.999)``.
        eps: Adam's ε, ``> 0``. Defaults to ``1e-8``.

    Raises:
        ValueError: an argument out of range (the message names it and its allowed range).
        KeyError: the env declares or emits no cost entry.

    Examples:
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("ToyHazard-v0", num_envs=4, seed=0)
        >>> budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8)
        >>> env = env.append_transform(budget)
        >>> td = env.rollout(3)
        >>> td["next", "cox_delta"].shape, td["next", "cox_delta"].dtype
        (torch.Size([4, 3, 1]), torch.float32)
        >>> budget.delta == math.e, budget.window_fill  # frozen: the window fills, δ stays
        (True, 8)
        >>> budget.recent_cost  # the start is far from the hazard: no cost yet
        0.0
        >>> budget = budget.unfreeze()  # what a training loop does once learning starts
        >>> td = env.rollout(3)
        >>> budget.delta > math.e  # 12 transitions under budget: δ grew by about 12 * lr
        True

        With a warm-up of 8 transitions (4 envs: 2 env steps) and adaptation after it:

        >>> env = make_env("ToyHazard-v0", num_envs=4, seed=0)
        >>> budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8, unfreeze_after=8)
        >>> env = env.append_transform(budget)
        >>> td = env.rollout(2)
        >>> budget.frozen, budget.delta == math.e
        (True, True)
        >>> td = env.rollout(1)
        >>> budget.frozen, budget.delta > math.e
        (False, True)
    """

    @rejects_cost_limit("q_cost_limit")
    def __init__(
        self,
        *,
        q_cost_limit: float,
        gamma: float,
        window: int = 2560,
        lr: float = 1e-4,
        delta_init: float = math.e,
        delta_max: float = 6.0,
        delta_min: float = 0.0,
        parametrization: str = "log",
        target: float | None = None,
        step_every: int = 1,
        frozen: bool = True,
        unfreeze_after: int | None = None,
        cost_key: NestedKey = "cost",
        delta_key: NestedKey = "cox_delta",
        betas: tuple[float, float] = ADAM_BETAS,
        eps: float = ADAM_EPS,
    ) -> None:
        delta_init = self._check_settings(
            q_cost_limit=q_cost_limit, gamma=gamma, window=window, lr=lr, delta_init=delta_init,
            delta_max=delta_max, delta_min=delta_min, parametrization=parametrization,
            target=target, step_every=step_every, frozen=frozen, unfreeze_after=unfreeze_after,
            betas=betas, eps=eps,
        )
        super().__init__(in_keys=[cost_key], out_keys=[delta_key])
        self.cost_key = cost_key
        self.delta_key = delta_key
        self._event_shape_cache: torch.Size | None = None

        self._register_state(window, delta_init)

    @classmethod
    def from_loss(cls, loss: Any, *, gamma: float, **kwargs: Any) -> CostRecentBudget:
        """The budget of a loss's constraint: ``q_cost_limit`` is ``loss.q_cost_limit``.

        So the limit ``d`` is given once, to the loss. ``gamma`` and the other keyword
        arguments are those of the constructor.

        Examples:
            >>> from torchrl.data import Bounded
            >>> from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
            >>> from coxq_torchrl.objectives import TQCCostLoss
            >>> loss = TQCCostLoss(make_tanh_normal_actor(3, Bounded(-1, 1, (2,))),
            ...                    make_quantile_critic(3, 2, 25), make_quantile_critic(3, 2, 25),
            ...                    q_cost_limit=2.5)
            >>> CostRecentBudget.from_loss(loss, gamma=0.99, window=8).q_cost_limit
            2.5
        """
        if "q_cost_limit" in kwargs:
            raise ValueError(
                f"from_loss reads q_cost_limit from the loss "
                f"({getattr(loss, 'q_cost_limit', None)!r}); got "
                f"q_cost_limit={kwargs['q_cost_limit']!r} as well."
            )
        limit = getattr(loss, "q_cost_limit", None)
        if limit is None:
            raise ValueError(
                f"loss must have a q_cost_limit (e.g. TQCCostLoss), got {type(loss).__name__}."
            )
        return cls(q_cost_limit=float(limit), gamma=gamma, **kwargs)

    def clone(self) -> CostRecentBudget:
        # ``Transform.clone`` shares the buffer tensors, and this transform updates them in
        # place: give the copy its own state (and its own optimizer over it).
        other = super().clone()
        for name, buf in self._buffers.items():
            other._buffers[name] = None if buf is None else buf.clone()
        other.__dict__.pop("_adam", None)
        other.__dict__.pop("_delta_scratch", None)
        return other

    # ---------------------------------------------------------------------------- env hooks
    def _event_shape(self) -> torch.Size:
        """The cost's shape without the env's batch dims (usually ``(1,)``)."""
        if self._event_shape_cache is None:
            parent = self.parent
            if parent is None:
                raise RuntimeError(
                    "CostRecentBudget must be attached to an environment before use."
                )
            spec = parent.full_observation_spec
            if self.cost_key not in spec.keys(True, True):
                raise missing_cost_error(self.cost_key, "the environment's observation spec")
            self._event_shape_cache = spec[self.cost_key].shape[len(parent.batch_size) :]
        return self._event_shape_cache

    def _write_delta(self, data: TensorDictBase, shape: torch.Size) -> TensorDictBase:
        # From the buffer, not ``self.delta``: nothing is read back to the host per step.
        delta = self.delta_tensor().to(torch.float32)
        data.set(self.delta_key, delta.expand(shape).clone())
        return data

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cost, moved = transition_costs(tensordict, next_tensordict, self.cost_key,
                                       "CostRecentBudget")
        collected = cost.reshape(-1)
        self.observe(collected if moved is None else collected[moved])
        return self._write_delta(next_tensordict, cost.shape)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        cost = tensordict_reset.get(self.cost_key, None)
        shape = (
            cost.shape
            if cost is not None
            else torch.Size((*tensordict_reset.batch_size, *self._event_shape()))
        )
        return self._write_delta(tensordict_reset, shape)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "CostRecentBudget adapts δ from the transitions an env collects; it is an env "
            "transform and cannot be applied to stored data (e.g. in a replay buffer)."
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.cost_key not in observation_spec.keys(True, True):
            raise missing_cost_error(self.cost_key, "the environment's observation spec")
        cost_spec = observation_spec[self.cost_key]
        self._event_shape_cache = cost_spec.shape[len(observation_spec.shape) :]
        observation_spec[self.delta_key] = Unbounded(
            shape=cost_spec.shape, dtype=torch.float32, device=cost_spec.device
        )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(q_cost_limit={self.q_cost_limit}, gamma={self.gamma}, "
            f"window={self.window}, lr={self.lr}, delta={self.delta:.4g}, "
            f"delta_min={self.delta_min}, delta_max={self.delta_max}, "
            f"parametrization={self.parametrization!r}, target={self.target}, "
            f"step_every={self.step_every}, fill={self.window_fill}, frozen={self.frozen}, "
            f"unfreeze_after={self.unfreeze_after})"
        )
