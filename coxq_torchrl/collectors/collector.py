"""``make_collector``: TorchRL's collectors set up for safe off-policy training.

One process: ``torchrl.collectors.Collector`` on the env (a ``CostRecentBudget`` the caller
appended to it adapts δ as an env transform, one Adam step per collected transition). Several
processes: ``MultiSyncCollector`` with atomic shared-memory weight sync, and δ adapted once, in
the main process, from every collected batch: :class:`SyncedDelta` holds δ as a buffer of the
policy the workers run, so ``update_policy_weights_()`` carries the new δ together with the new
weights. Both ways δ is updated by the same :meth:`CostRecentBudget.observe`. Neither modifies
the env it is given.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from coxq_torchrl.transforms import CostRecentBudget, missing_cost_error

__all__ = ["BudgetFromBatches", "SyncedDelta", "make_collector"]

log = logging.getLogger(__name__)


def _int(name: str, value: Any, low: int, allowed: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be {allowed}, got {value!r}.")
    return value


class SyncedDelta(TensorDictModuleBase):
    """Run ``policy`` with δ written as ``delta_key`` from a buffer that weight sync carries.

    What a multi-process collector runs in its workers when δ is adapted in the main process:
    the buffer ``delta`` is part of the module's weights, so an atomic
    ``update_policy_weights_()`` hands the workers the new δ with the critics, λ and actor it
    goes with. :class:`~coxq_torchrl.modules.COXExplorationModule` reads ``delta_key`` before
    its fixed ``delta``.

    Args:
        policy: the collection policy (e.g. a ``COXExplorationModule``).
        delta: the initial δ, ``>= 0``.
        delta_key: where δ is written (default ``"cox_delta"``), shaped ``(*batch, 1)``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> policy = TensorDictModule(lambda d: d * 2, in_keys=["cox_delta"], out_keys=["out"])
        >>> synced = SyncedDelta(policy, delta=1.5)
        >>> synced(TensorDict(batch_size=[3]))["out"].squeeze(-1)
        tensor([3., 3., 3.])
    """

    def __init__(
        self, policy: TensorDictModuleBase, delta: float, *, delta_key: NestedKey = "cox_delta"
    ) -> None:
        super().__init__()
        if isinstance(delta, bool) or not isinstance(delta, (int, float)) or not delta >= 0:
            raise ValueError(f"delta must be a number >= 0, got {delta!r}.")
        self.policy = policy
        self.delta_key = unravel_key(delta_key)
        device = next((p.device for p in policy.parameters()), torch.device("cpu"))
        self.register_buffer("delta", torch.tensor(float(delta), device=device))
        self.in_keys = [k for k in policy.in_keys if unravel_key(k) != self.delta_key]
        self.out_keys = list(dict.fromkeys([*policy.out_keys, self.delta_key]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        delta = self.delta.to(tensordict.device or self.delta.device)
        tensordict.set(self.delta_key, delta.expand(*tensordict.batch_size, 1).clone())
        return self.policy(tensordict)


class BudgetFromBatches:
    """Collector post-processing: adapt ``budget`` from each batch, then set ``synced.delta``.

    The batch's ``("next", cost_key)`` entries are fed to :meth:`CostRecentBudget.observe` one
    time step (the batch's last dimension) at a time, every env of every worker together, which
    is what the same budget attached to a single process's batched env does within a step.
    Runs in the main process (``MultiSyncCollector`` applies ``postproc`` there).

    Args:
        budget: the main process's ``CostRecentBudget`` (attached to no worker env).
        synced: the :class:`SyncedDelta` the collector's workers run.
    """

    def __init__(self, budget: CostRecentBudget, synced: SyncedDelta) -> None:
        self.budget, self.synced = budget, synced
        self.cost_key = unravel_key(("next", budget.cost_key))
        self.next_delta_key = unravel_key(("next", budget.delta_key))

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        keys = batch.keys(True)
        if self.next_delta_key in keys:
            raise ValueError(
                f"the collected batch has {self.next_delta_key!r}: the workers' envs carry their "
                "own CostRecentBudget. With workers > 0 give the budget to make_collector only "
                "(build the worker envs without it)."
            )
        if self.cost_key not in keys:
            raise missing_cost_error(self.cost_key, "the collected batch")
        cost = batch.get(self.cost_key)
        time_dim = batch.ndim - 1
        for t in range(batch.shape[time_dim]):
            self.budget.observe(cost.select(time_dim, t))
        with torch.no_grad():  # from the buffer: no read back to the host
            self.synced.delta.copy_(self.budget.delta_tensor())
        return batch


def _env_fns(env: Any, workers: int) -> list[Callable[[], EnvBase]]:
    if isinstance(env, EnvBase):
        raise ValueError(
            f"workers={workers} needs env constructors (a callable or a list of {workers} "
            f"callables returning an env), got an env instance {type(env).__name__}."
        )
    fns = [env] * workers if callable(env) else list(env)
    if len(fns) != workers or not all(callable(f) for f in fns):
        raise ValueError(
            f"env must be one callable or {workers} callables for workers={workers}, got "
            f"{len(fns)} items."
        )
    return fns


def make_collector(
    env: EnvBase | Callable[[], EnvBase] | Sequence[Callable[[], EnvBase]],
    policy: TensorDictModuleBase,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int = 0,
    workers: int = 0,
    budget: CostRecentBudget | None = None,
    device: torch.device | str = "cpu",
) -> Collector | MultiSyncCollector:
    """A TorchRL collector for ``policy`` on ``env``, exploring (``ExplorationType.RANDOM``).

    ``workers=0``: a ``torchrl.collectors.Collector`` on ``env`` (an env, or a callable building
    one). ``budget``, if given, must already be one of the env's transforms (append it first:
    ``env.append_transform(budget)``, outermost, so that its window spans every env of the
    batch); it adapts δ after every step. An env without it is refused: this function never
    adds transforms to the env it is given.

    ``workers > 0``: a ``MultiSyncCollector`` over ``workers`` processes (``env``: one env
    constructor, or one per worker; ``frames_per_batch`` is split evenly between them) with
    ``SharedMemWeightSyncScheme(atomic=True)``: a worker sees new weights only when
    ``collector.update_policy_weights_()`` is called (after the updates of a batch), never a
    mix of old and new. With ``budget``, δ is one adaptation across all workers: the budget
    stays in this process (attached to no worker env; the first batch checks), is fed every
    collected batch (:class:`BudgetFromBatches`), and the workers run the policy wrapped in
    :class:`SyncedDelta`, so each ``update_policy_weights_()`` also sends the new δ. Within a
    batch the workers act with the δ of the previous sync.

    **When δ starts adapting.** A budget with a schedule of its own (``unfreeze_after``, or
    unfrozen) keeps it. A budget that is frozen with none and not frozen on purpose (the
    constructor's default) is set to start when this collector's random frames end:
    ``budget.unfreeze_after_next(init_random_frames)`` (logged), so δ stays at its initial
    value through the uniform-random warm-up and adapts from the first policy transition on. A
    budget frozen with :meth:`~coxq_torchrl.transforms.CostRecentBudget.freeze` stays frozen.

    Neither collector adds the ``InitTracker`` that TorchRL's collectors look for
    (``auto_register_policy_transforms=False``, the same under torchrl 0.15 and 0.16): the
    policies here do not read ``"is_init"``, and every env of
    :func:`~coxq_torchrl.envs.make_env` carries one already.

    Data is stored on CPU; the first ``init_random_frames`` transitions (over all workers) use
    uniform random actions.

    Args:
        env: the env (``workers=0``), or env constructor(s).
        policy: the collection policy (e.g. a
            :class:`~coxq_torchrl.modules.COXExplorationModule`).
        frames_per_batch: transitions per batch, ``>= 1``; a multiple of ``workers``.
        total_frames: transitions in all, ``>= 1``.
        init_random_frames: uniform random transitions first, ``>= 0``.
        workers: ``0`` (this process) or the number of collector processes.
        budget: the ``CostRecentBudget`` that adapts δ (``None``: δ is whatever the env or
            the policy provides).
        device: where the policy runs.

    Returns:
        The collector; iterate it for batches, call ``update_policy_weights_()`` after each
        batch's updates when ``workers > 0``, and ``shutdown()`` at the end.

    Raises:
        ValueError: an argument out of range, an env instance with ``workers > 0``, a budget
            that is not a transform of the env (``workers=0``) or is attached to another env,
            or (first batch) worker envs with their own budget.

    Examples:
        >>> from coxq_torchrl.envs import make_env
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> from coxq_torchrl.transforms import CostRecentBudget
        >>> env = make_env("ToyHazard-v0", num_envs=2, seed=0)
        >>> actor = make_tanh_normal_actor(6, env.action_spec_unbatched, num_cells=[8])
        >>> budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8)
        >>> env = env.append_transform(budget)  # the caller attaches it
        >>> collector = make_collector(env, actor, frames_per_batch=4, total_frames=8,
        ...                            init_random_frames=4, budget=budget)
        >>> budget.unfreeze_after  # δ is held through the 4 random frames
        4
        >>> [tuple(batch.shape) for batch in collector]
        [(2, 2), (2, 2)]
        >>> budget.frozen, budget.collected
        (False, 8)
        >>> collector.shutdown()
    """
    frames_per_batch = _int("frames_per_batch", frames_per_batch, 1, "an integer >= 1")
    total_frames = _int("total_frames", total_frames, 1, "an integer >= 1")
    init_random_frames = _int("init_random_frames", init_random_frames, 0, "an integer >= 0")
    workers = _int("workers", workers, 0, "an integer >= 0")
    if budget is not None and not isinstance(budget, CostRecentBudget):
        raise ValueError(f"budget must be a CostRecentBudget or None, got {budget!r}.")
    common = dict(
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        exploration_type=ExplorationType.RANDOM,
        policy_device=device,
        storing_device="cpu",
        env_device="cpu",
        # Never modify the env: the policies need no InitTracker (make_env's envs have one).
        auto_register_policy_transforms=False,
    )
    if workers:
        if frames_per_batch % workers:
            raise ValueError(
                f"frames_per_batch={frames_per_batch} must be a multiple of workers={workers}."
            )
        fns = _env_fns(env, workers)
        postproc = None
        if budget is not None:
            _schedule(budget, init_random_frames)
            policy = SyncedDelta(policy, budget.delta, delta_key=budget.delta_key)
            postproc = BudgetFromBatches(budget, policy)
        schemes = {"policy": SharedMemWeightSyncScheme(atomic=True)}
        return MultiSyncCollector(
            fns, policy, weight_sync_schemes=schemes, postproc=postproc, **common
        )
    if not isinstance(env, EnvBase):
        if not callable(env):
            raise ValueError(f"env must be an env or a callable with workers=0, got {env!r}.")
        env = env()
    if budget is not None:
        attached = isinstance(env, TransformedEnv) and any(t is budget for t in env.transform)
        if not attached:
            if budget.parent is not None:
                raise ValueError(
                    "budget is a transform of another env; attach it to the collected env only."
                )
            raise ValueError(
                "budget is not a transform of env: with workers=0 it adapts δ as the env's "
                "outermost transform, and make_collector does not add transforms to the env it "
                "is given. Append it first: env = env.append_transform(budget)."
            )
        _schedule(budget, init_random_frames)
    return Collector(env, policy, **common)


def _schedule(budget: CostRecentBudget, init_random_frames: int) -> None:
    """Start a budget that nothing schedules when the collector's random frames end."""
    if budget.waits_for_unfreeze:
        budget.unfreeze_after_next(init_random_frames)
        log.info(
            "CostRecentBudget had no schedule: delta adapts after the %d random frames "
            "(unfreeze_after=%d).", init_random_frames, budget.unfreeze_after,
        )
