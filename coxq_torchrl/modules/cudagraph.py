"""The collection policy replayed as a CUDA graph (``tensordict.nn.CudaGraphModule``)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import CudaGraphModule, TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = ["CudaGraphPolicy", "cudagraph_policy"]


class CudaGraphPolicy(TensorDictModuleBase):
    """A policy whose ``ExplorationType.RANDOM`` calls replay one captured CUDA graph.

    At collection batch sizes a step of :class:`~coxq_torchrl.modules.COXExplorationModule`
    is a few hundred small kernels, whose launches cost more than their work; a CUDA graph
    launches them all with one call. The graph fixes the branch taken at capture, and the
    module branches on the exploration type, so only ``RANDOM`` calls (what collectors use)
    are replayed; any other type runs the wrapped policy eagerly. Inputs must keep their keys,
    shapes and device (one collector's steps do); the first ``warmup`` calls run eagerly and
    record the graph. ``parameters()`` are the wrapped policy's, so weight sync still applies.
    Without CUDA, ``CudaGraphModule`` warns and every call runs eagerly.

    Args:
        policy: the tensordict policy to replay (e.g. the exploration module).

    Keyword Args:
        warmup: calls before the capture (default 3; ``CudaGraphModule``'s ``warmup``).

    Examples:
        >>> import warnings
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
        >>> with warnings.catch_warnings():  # without CUDA it warns, then runs eagerly
        ...     warnings.simplefilter("ignore")
        ...     policy = cudagraph_policy(actor)
        >>> td = TensorDict(observation=torch.randn(4, 3), batch_size=[4])
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     policy(td)["action"].shape
        torch.Size([4, 2])
    """

    def __init__(self, policy: TensorDictModuleBase, *, warmup: int = 3) -> None:
        super().__init__()
        if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 1:
            raise ValueError(f"warmup must be an integer >= 1, got {warmup!r}.")
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)
        # Not an nn.Module (by design), so it is a plain attribute: nothing is registered twice.
        self._graph = CudaGraphModule(policy, warmup=warmup)

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:  # the wrapped policy's settings (mode, delta, ...)
            return getattr(self._modules["policy"], name)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():
            if exploration_type() == ExplorationType.RANDOM:
                return self._graph(tensordict)
            return self.policy(tensordict)


def cudagraph_policy(policy: TensorDictModuleBase, *, warmup: int = 3) -> CudaGraphPolicy:
    """Wrap ``policy`` so that its collection calls replay a CUDA graph (see
    :class:`CudaGraphPolicy`); for a policy whose parameters and inputs live on a CUDA device.
    """
    return CudaGraphPolicy(policy, warmup=warmup)
