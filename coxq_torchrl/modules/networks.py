"""Actor and critic factories with the reference architecture (docs/ALGORITHM.md, "Critics")."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

__all__ = ["make_tanh_normal_actor", "make_quantile_critic"]


class Float32OutputMLP(MLP):
    """``torchrl.modules.MLP`` whose output is float32 when it ran in half precision.

    Under bf16 autocast (``optim.precision=bf16``) the layers multiply in bf16; what reads the
    output (the Tanh-Normal's log-prob, quantile losses, reductions) then still works in
    float32. Same parameters and state dict as ``MLP``.

    Examples:
        >>> import torch
        >>> mlp = Float32OutputMLP(in_features=3, out_features=2, num_cells=[4])
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     mlp(torch.randn(5, 3)).dtype
        torch.float32
    """

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        out = super().forward(*inputs)
        if out.dtype in (torch.bfloat16, torch.float16):
            out = out.float()
        return out


def _check_cells(num_cells: Sequence[int]) -> list[int]:
    cells = list(num_cells)
    if not cells or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in cells):
        raise ValueError(f"num_cells must be a non-empty list of positive ints, got {num_cells!r}.")
    return cells


def make_tanh_normal_actor(
    observation_dim: int,
    action_spec: TensorSpec,
    *,
    num_cells: Sequence[int] = (256, 256),
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    """SAC's squashed-Gaussian policy: ``a = tanh(u)``, ``u ~ N(loc(s), scale(s)²)``.

    The MLP writes the pre-tanh ``"loc"`` and ``"scale"`` entries, which the exploration module
    shifts; ``TanhNormal`` maps samples into the action spec's bounds.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
        >>> actor(TensorDict(observation=torch.randn(4, 3), batch_size=[4]))["action"].shape
        torch.Size([4, 2])
    """
    if observation_dim < 1:
        raise ValueError(f"observation_dim must be >= 1, got {observation_dim}.")
    action_dim = action_spec.shape[-1]
    net = nn.Sequential(
        Float32OutputMLP(
            in_features=observation_dim,
            out_features=2 * action_dim,
            num_cells=_check_cells(num_cells),
            activation_class=nn.ReLU,
            # In place: the matrix product before it does not need its output for backward,
            # so this saves an allocation and a pass per layer.
            activation_kwargs={"inplace": True},
        ),
        NormalParamExtractor(),
    )
    module = TensorDictModule(net, in_keys=[observation_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )


def make_quantile_critic(
    observation_dim: int,
    action_dim: int,
    num_quantiles: int,
    *,
    num_cells: Sequence[int] = (256, 256),
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
) -> ValueOperator:
    """``MLP(obs ‖ action → num_cells → num_quantiles)`` under ``"state_action_value"``.

    ``num_quantiles=1`` gives a point critic (SAC-Lag).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = make_quantile_critic(3, 2, 25, num_cells=[8])
        >>> td = TensorDict(observation=torch.randn(4, 3), action=torch.rand(4, 2), batch_size=[4])
        >>> critic(td)["state_action_value"].shape
        torch.Size([4, 25])
    """
    if num_quantiles < 1:
        raise ValueError(f"num_quantiles must be >= 1, got {num_quantiles}.")
    mlp = Float32OutputMLP(
        in_features=observation_dim + action_dim,
        out_features=num_quantiles,
        num_cells=_check_cells(num_cells),
        activation_class=nn.ReLU,
        activation_kwargs={"inplace": True},  # see make_tanh_normal_actor
    )
    return ValueOperator(mlp, in_keys=[observation_key, action_key])
