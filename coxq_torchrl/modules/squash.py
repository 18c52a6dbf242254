"""The TanhNormal's map from pre-tanh ``u`` to actions, and its elementwise derivative."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["TanhSquash"]


class TanhSquash:
    """``u ↦ low + (high − low)(tanh(u) + 1)/2``, as :class:`~torchrl.modules.TanhNormal` maps
    its pre-tanh samples to actions (with its safe tanh: strictly inside the bounds).

    A plain object, not an ``nn.Module``: the bounds are settings of the actor's distribution,
    not state of the policy that holds it. They are copied to each device and dtype once (no
    host-to-device copy per step, which a CUDA-graph capture would also refuse).

    Args:
        low: the lower action bound (a number or a tensor broadcasting to the action).
        high: the upper action bound.

    Examples:
        >>> import torch
        >>> squash = TanhSquash(-1.0, 1.0)
        >>> action, slope = squash.with_grad(torch.zeros(2))
        >>> squash(torch.zeros(2)).tolist(), slope.tolist()
        ([0.0, 0.0], [1.0, 1.0])
    """

    def __init__(self, low: Tensor | float, high: Tensor | float) -> None:
        self._low = torch.as_tensor(low, dtype=torch.float32)
        self._high = torch.as_tensor(high, dtype=torch.float32)
        self._unit_bounds = bool((self._low == -1).all() and (self._high == 1).all())
        self._bounds_cache: dict[tuple, tuple[Tensor, Tensor]] = {}

    def __call__(self, u: Tensor) -> Tensor:
        eps = torch.finfo(u.dtype).eps
        # TanhNormal's safe tanh keeps samples strictly inside the bounds; so do we.
        t = torch.tanh(u).clamp(-1 + eps, 1 - eps)
        if self._unit_bounds:
            return t
        low, high = self._bounds_like(u)
        return low + (high - low) * (t + 1) / 2

    def with_grad(self, u: Tensor) -> tuple[Tensor, Tensor]:
        """``(self(u), d self(u)/du)``, the derivative as autograd gives it (elementwise)."""
        eps = torch.finfo(u.dtype).eps
        raw = torch.tanh(u)
        t = raw.clamp(-1 + eps, 1 - eps)
        # clamp passes the gradient where its input is inside [min, max], i.e. where it left
        # the input as it was; tanh' = 1 − tanh² (rsub: what ``1 - x`` runs, without the
        # Python wrapper of Tensor.__rsub__).
        slope = torch.rsub(raw * raw, 1) * (t == raw)
        if self._unit_bounds:
            return t, slope
        low, high = self._bounds_like(u)
        return low + (high - low) * (t + 1) / 2, slope * ((high - low) / 2)

    def _bounds_like(self, u: Tensor) -> tuple[Tensor, Tensor]:
        """The action bounds on ``u``'s device and dtype, copied there once."""
        key = (u.device, u.dtype)
        cached = self._bounds_cache.get(key)
        if cached is None:
            cached = (self._low.to(u.device, u.dtype), self._high.to(u.device, u.dtype))
            self._bounds_cache[key] = cached
        return cached
