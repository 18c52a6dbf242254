"""``CostRecentBudget``: adapt the exploration radius δ to the recent collection cost."""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from coxq_torchrl.transforms.cost_signal import missing_cost_error

__all__ = ["CostRecentBudget"]

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}.")
    return float(value)


def _check(name: str, value: Any, allowed: str, ok) -> float:
    """``float(value)`` if ``ok(value)`` holds (NaN never does), else a ``ValueError``."""
    value = _number(name, value)
    if math.isnan(value) or not ok(value):
        raise ValueError(f"{name} must be in {allowed}, got {value!r}.")
    return value


class CostRecentBudget(Transform):
    """Adapt the exploration radius δ to the cost of the most recently collected transitions.

    COX-Q's exploration shifts the policy mean within a Mahalanobis ball of radius δ
    (DESIGN.md §4, "Macro-adaptation of δ (CostRecentBudget)"). This transform sets that
    radius from the agent's recent behaviour: it keeps the costs of the last ``window``
    transitions collected from the env it is attached to (all members of a batch together),
    turns their mean into a recent cost on the Q scale,

        c̄ = mean(costs in the window) / (1 − γ),

    and after every collected transition takes one Adam step on log δ that minimises

        L(log δ) = δ · (c̄ − d),   ∂L/∂log δ = δ · (c̄ − d),

    with ``d = cost_limit`` (also on the Q scale). So δ grows while recent collection is under
    budget (c̄ < d: the agent may explore further) and shrinks when it is over (c̄ > d). After
    each step log δ is clamped to ``log(delta_max)``. Note the sign: the paper's text writes this
    objective with the opposite sign, but the authors' code and the behaviour the paper
    describes ("safe zones use the full budget, unsafe zones stay conservative") follow the one
    used here.

    Each env step of a batch of ``B`` envs collects ``B`` transitions: their ``B`` costs are
    pushed into the window first (in the flattened batch order), then ``B`` sequential Adam steps
    are taken, all with the same c̄ (the gradient still changes between them, since δ does). A
    step whose input carries a partial-step mask (``"_step"``) only counts the envs that moved.
    Before any cost has been seen c̄ is undefined and δ is left alone.

    The current δ is written as ``delta_key`` (float32, shaped like the cost, i.e. like the
    reward: ``batch + (1,)``) into every reset output (the current value) and every step output
    (the value after that step's updates), and declared in the observation spec, so collectors
    store it with the data and the exploration module can read it from the root tensordict.

    State (registered buffers, so ``state_dict()``/``load_state_dict()`` checkpoint it whole): the
    ring buffer of costs, its fill count and next write position, log δ, Adam's first and second
    moments and step count. :meth:`clone` gives an independent copy of that state.

    **Frozen mode.** When ``frozen`` (or after :meth:`freeze`), δ and the Adam state do not
    change, but the window keeps recording costs, so :attr:`recent_cost` stays a live
    diagnostic and :meth:`unfreeze` resumes from an up-to-date window. ``frozen`` is a mode, not
    state: it is not part of the ``state_dict``.

    **Where to put it.** On the *training* env only (an evaluation env would mix evaluation
    costs into the budget, or, with a separate instance, adapt a δ nobody uses), after
    :class:`CostSignal` (it needs the canonical ``"cost"`` entry). For a ``SerialEnv`` or
    ``ParallelEnv`` of copies, append it to the *outer* ``TransformedEnv`` (as
    ``env.append_transform`` does on what :func:`~coxq_torchrl.envs.make_env` returns): it then
    runs in the main process and its window spans all envs. Inside each worker it would keep a
    separate window and δ per copy. It does not act on stored data (``forward`` raises).

    Args:
        cost_limit: ``d``, the budget on the Q scale (``(D / T) / (1 − γ)``), ``>= 0``.
        gamma: the discount γ used for the Q scale, in ``[0, 1)``.
        window: ``W``, how many of the latest transitions the recent cost averages, ``>= 1``.
            Defaults to 2560.
        lr: Adam's learning rate on log δ, ``> 0``. Defaults to ``1e-4``.
        delta_init: the initial δ, in ``(0, delta_max]``. Defaults to ``e``.
        delta_max: the cap δ̄, ``> 0``. Defaults to 6.
        frozen: start frozen (see above). Defaults to ``False``.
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
        >>> budget = CostRecentBudget(cost_limit=2.0, gamma=0.99, window=8)
        >>> env = env.append_transform(budget)
        >>> td = env.rollout(3)
        >>> td["next", "cox_delta"].shape, td["next", "cox_delta"].dtype
        (torch.Size([4, 3, 1]), torch.float32)
        >>> budget.window_fill  # 3 steps of 4 envs, capped at the window
        8
        >>> budget.recent_cost  # the start is far from the hazard: no cost yet
        0.0
        >>> budget.delta > math.e  # 12 transitions under budget: δ grew by about 12 * lr
        True
    """

    def __init__(
        self,
        *,
        cost_limit: float,
        gamma: float,
        window: int = 2560,
        lr: float = 1e-4,
        delta_init: float = math.e,
        delta_max: float = 6.0,
        frozen: bool = False,
        cost_key: NestedKey = "cost",
        delta_key: NestedKey = "cox_delta",
        betas: tuple[float, float] = ADAM_BETAS,
        eps: float = ADAM_EPS,
    ) -> None:
        self.cost_limit = _check("cost_limit", cost_limit, "[0, inf)", lambda x: 0 <= x < math.inf)
        self.gamma = _check("gamma", gamma, "[0, 1)", lambda x: 0 <= x < 1)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an integer in [1, inf), got {window!r}.")
        self.lr = _check("lr", lr, "(0, inf)", lambda x: 0 < x < math.inf)
        self.delta_max = _check("delta_max", delta_max, "(0, inf)", lambda x: 0 < x < math.inf)
        delta_init = _check(
            "delta_init",
            delta_init,
            f"(0, delta_max={self.delta_max}]",
            lambda x: 0 < x <= self.delta_max,
        )
        if not isinstance(frozen, bool):
            raise ValueError(f"frozen must be a bool, got {frozen!r}.")
        if not isinstance(betas, (tuple, list)) or len(betas) != 2:
            raise ValueError(f"betas must be a pair (beta1, beta2) in [0, 1), got {betas!r}.")
        beta1 = _check("betas[0]", betas[0], "[0, 1)", lambda x: 0 <= x < 1)
        beta2 = _check("betas[1]", betas[1], "[0, 1)", lambda x: 0 <= x < 1)
        self.eps = _check("eps", eps, "(0, inf)", lambda x: 0 < x < math.inf)

        super().__init__(in_keys=[cost_key], out_keys=[delta_key])
        self.cost_key = cost_key
        self.delta_key = delta_key
        self.window = window
        self.betas = (beta1, beta2)
        self.frozen = frozen
        self._log_delta_max = math.log(self.delta_max)
        self._event_shape_cache: torch.Size | None = None

        f64 = torch.float64
        self.register_buffer("_costs", torch.zeros(window, dtype=f64))
        self.register_buffer("_fill", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_next", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_log_delta", torch.tensor(math.log(delta_init), dtype=f64))
        self.register_buffer("_adam_m", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_v", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_t", torch.zeros((), dtype=torch.int64))

    # ----------------------------------------------------------------------------- read-only
    @property
    def delta(self) -> float:
        """The current exploration radius δ."""
        return math.exp(self._log_delta.item())

    @property
    def window_fill(self) -> int:
        """How many transitions the window holds (at most ``window``)."""
        return int(self._fill.item())

    @property
    def recent_cost(self) -> float:
        """c̄: the mean cost in the window on the Q scale (``/ (1 − γ)``); NaN while empty."""
        fill = self.window_fill
        if fill == 0:
            return math.nan
        return self._costs[:fill].mean().item() / (1.0 - self.gamma)

    # ------------------------------------------------------------------------------- control
    def freeze(self) -> CostRecentBudget:
        """Stop adapting δ (the window keeps recording costs). Returns ``self``."""
        self.frozen = True
        return self

    def unfreeze(self) -> CostRecentBudget:
        """Resume adapting δ. Returns ``self``."""
        self.frozen = False
        return self

    def clone(self) -> CostRecentBudget:
        # ``Transform.clone`` shares the buffer tensors, and this transform updates them in
        # place: give the copy its own state.
        other = super().clone()
        for name, buf in self._buffers.items():
            other._buffers[name] = None if buf is None else buf.clone()
        return other

    # -------------------------------------------------------------------------------- update
    def _push(self, costs: torch.Tensor) -> None:
        """Append a flat vector of costs to the ring buffer (oldest entries are overwritten)."""
        n = costs.numel()
        size = self.window
        if n >= size:
            # Only the latest ``size`` survive; the write position advances as if all n were
            # written one by one.
            start = (self._next.item() + n) % size
            idx = (torch.arange(size, device=self._costs.device) + start) % size
            self._costs[idx] = costs[-size:].to(self._costs)
        else:
            idx = (torch.arange(n, device=self._costs.device) + self._next.item()) % size
            self._costs[idx] = costs.to(self._costs)
        self._next.fill_((self._next.item() + n) % size)
        self._fill.fill_(min(size, self._fill.item() + n))

    def _adam_steps(self, n: int) -> None:
        """``n`` sequential Adam steps on log δ for L = δ (c̄ − d), c̄ fixed, then the cap."""
        fill = self._fill.item()
        if n == 0 or fill == 0:
            return
        excess = self._costs[:fill].mean().item() / (1.0 - self.gamma) - self.cost_limit
        beta1, beta2 = self.betas
        lr, eps, cap = self.lr, self.eps, self._log_delta_max
        log_delta = self._log_delta.item()
        m = self._adam_m.item()
        v = self._adam_v.item()
        t = self._adam_t.item()
        for _ in range(n):
            grad = math.exp(log_delta) * excess
            t += 1
            m = beta1 * m + (1.0 - beta1) * grad
            v = beta2 * v + (1.0 - beta2) * grad * grad
            # torch.optim.Adam's arithmetic: lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps).
            bias1 = 1.0 - beta1**t
            bias2 = 1.0 - beta2**t
            log_delta -= (lr / bias1) * m / (math.sqrt(v) / math.sqrt(bias2) + eps)
            if log_delta > cap:
                log_delta = cap
        self._log_delta.fill_(log_delta)
        self._adam_m.fill_(m)
        self._adam_v.fill_(v)
        self._adam_t.fill_(t)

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
        data.set(
            self.delta_key,
            torch.full(shape, self.delta, dtype=torch.float32, device=self._costs.device),
        )
        return data

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cost = next_tensordict.get(self.cost_key, None)
        if cost is None:
            raise missing_cost_error(self.cost_key, "the step output")
        batch = next_tensordict.batch_size
        if cost.numel() != batch.numel():
            raise ValueError(
                f"CostRecentBudget expects one cost per transition: {self.cost_key!r} has shape "
                f"{tuple(cost.shape)} for a batch of {tuple(batch)}."
            )
        collected = cost.reshape(batch.numel())
        stepped = tensordict.get("_step", None) if tensordict is not None else None
        if stepped is not None and stepped.numel() == batch.numel():
            collected = collected[stepped.reshape(-1).to(collected.device)]
        if collected.numel():
            self._push(collected.detach())
            if not self.frozen:
                self._adam_steps(collected.numel())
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
            f"{type(self).__name__}(cost_limit={self.cost_limit}, gamma={self.gamma}, "
            f"window={self.window}, lr={self.lr}, delta={self.delta:.4g}, "
            f"delta_max={self.delta_max}, fill={self.window_fill}, frozen={self.frozen})"
        )
