"""How ``optim.compile=true`` compiles the update: the inductor options and a joint-graph pass.

Why a pass: when inductor compiles a forward and backward together, its partitioner chooses
which forward values the backward reads. For a ReLU it keeps the comparison mask
``relu(x) <= 0`` (a bool tensor, a quarter of the float output's size) rather than the output
itself, even where the output is kept anyway for the next layer's weight gradient. On the CPU
the generated code that writes or reads a bool tensor is slow: with torch 2.13 on one AVX-512
thread, ``x <= 0`` for 5x256x256 floats takes about 30x as long compiled as in eager, and the
velocity-size update with those masks ran 3x slower than eager. :class:`RecomputeBoolMasks`
marks every comparison that produces a bool tensor as "recompute in backward", so the backward
recomputes the mask from the comparison's inputs (for a ReLU, the output it keeps anyway) inside
a fused kernel, and no bool tensor is written to memory. Where those inputs were not kept
already, the backward keeps them instead of the mask: more memory, which is cheap at these
sizes.
"""

from __future__ import annotations

import torch
from torch._inductor.custom_graph_pass import CustomGraphPass
from torch.utils.checkpoint import CheckpointPolicy

__all__ = ["RecomputeBoolMasks", "inductor_options"]

_aten = torch.ops.aten
_COMPARISONS = frozenset({_aten.le, _aten.lt, _aten.ge, _aten.gt, _aten.eq, _aten.ne})


class RecomputeBoolMasks(CustomGraphPass):
    """Joint-graph pass: never save a comparison's bool output for the backward.

    Tags each ``le/lt/ge/gt/eq/ne`` node whose output is a bool tensor with
    ``CheckpointPolicy.MUST_RECOMPUTE``, which the partitioner honours: the backward recomputes
    it from the comparison's inputs. Install it as inductor's ``joint_custom_post_pass`` (see
    :func:`inductor_options`).

    Examples:
        >>> import torch
        >>> from torch.fx.experimental.proxy_tensor import make_fx
        >>> gm = make_fx(lambda x: torch.where(x <= 0, 0.0, x), tracing_mode="fake")(
        ...     torch.randn(3))
        >>> RecomputeBoolMasks()(gm.graph)
        1
        >>> [n.meta.get("recompute") for n in gm.graph.nodes if n.name.startswith("le")]
        [<CheckpointPolicy.MUST_RECOMPUTE: 2>]
    """

    def __call__(self, graph: torch.fx.Graph) -> int:
        tagged = 0
        for node in graph.nodes:
            if node.op != "call_function":
                continue
            packet = getattr(node.target, "overloadpacket", None)
            val = node.meta.get("val")
            if (
                packet in _COMPARISONS
                and isinstance(val, torch.Tensor)
                and val.dtype == torch.bool
            ):
                node.meta["recompute"] = CheckpointPolicy.MUST_RECOMPUTE
                tagged += 1
        return tagged

    def uuid(self) -> str:
        # The pass's behaviour is fixed by this module; bump the suffix when it changes, so
        # inductor's cache does not reuse graphs compiled with an older version.
        return f"{__name__}.RecomputeBoolMasks.v1"


def inductor_options() -> dict[str, object]:
    """The ``options`` for ``torch.compile`` of the update (inductor config keys)."""
    return {"joint_custom_post_pass": RecomputeBoolMasks()}
