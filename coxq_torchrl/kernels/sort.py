"""NumPy's sort and argsort for CPU constants, eagerly and (the sort) inside compiled graphs.

NumPy's are several times faster than torch's for rows of ~100 values on one CPU thread.
Inside a compiled graph the sort goes through :func:`~coxq_torchrl.kernels.numpy_sort_last`,
a custom op (a NumPy call would be traced and turned back into ``torch.sort``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from coxq_torchrl.kernels._numpy_sort import numpy_sort_last

__all__ = ["argsort_rows", "sorted_last"]


def sorted_last(x: Tensor) -> Tensor:
    """``x`` sorted ascending along its last dim (values only), as ``torch.sort`` sorts it.

    Constants on the CPU go through NumPy's sort, which is about 20x faster than
    ``torch.sort`` for rows of ~100 atoms on one thread (same values: a sort is unique);
    in a compiled graph through the same sort as a custom op (:func:`numpy_sort_last`).
    Anything else (a GPU tensor, one that needs a gradient) goes to ``torch.sort``.

    Examples:
        >>> sorted_last(torch.tensor([[2.0, -1.0, 0.5]]))
        tensor([[-1.0000,  0.5000,  2.0000]])
    """
    if (
        x.device.type == "cpu"
        and not x.requires_grad
        and x.dtype in (torch.float32, torch.float64)
    ):
        if torch.compiler.is_compiling():
            return numpy_sort_last(x)
        return torch.from_numpy(np.sort(x.detach().numpy(), axis=-1))
    return x.sort(dim=-1).values


def argsort_rows(x_BP: Tensor) -> Tensor:
    """Per-row ascending order of ``x_BP`` (int64), ties in any order.

    On the CPU, NumPy's argsort (about 10x faster than ``torch.argsort`` for rows of ~100
    values on one thread); elsewhere, and under ``torch.compile``, torch's.

    Examples:
        >>> argsort_rows(torch.tensor([[2.0, -1.0, 0.5]]))
        tensor([[1, 2, 0]])
    """
    if x_BP.device.type == "cpu" and not torch.compiler.is_compiling() and x_BP.dtype in (
        torch.float32,
        torch.float64,
    ):
        return torch.from_numpy(np.argsort(x_BP.detach().numpy(), axis=-1))
    return x_BP.argsort(dim=-1)
