"""NumPy's sort as a PyTorch custom op, so that a ``torch.compile``d graph can call it.

Inside a compiled graph a NumPy call would be traced (and turned back into ``torch.sort``);
as an opaque custom op it stays NumPy's: about 7x (128 rows of 50) to 25x (256 rows of 125)
faster than ``torch.sort`` on one CPU thread. For constants only (no autograd formula). This
module's ``np`` serves the op alone (the tests count its calls through it).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["numpy_sort_last"]


@torch.library.custom_op("coxq_torchrl::numpy_sort_last", mutates_args=(), device_types="cpu")
def numpy_sort_last(x: Tensor) -> Tensor:
    """``x`` (a CPU float tensor without gradient) sorted ascending along its last dim.

    Examples:
        >>> numpy_sort_last(torch.tensor([[3.0, 1.0, 2.0]]))
        tensor([[1., 2., 3.]])
    """
    return torch.from_numpy(np.sort(x.numpy(), axis=-1))


@numpy_sort_last.register_fake
def _(x: Tensor) -> Tensor:
    return x.new_empty(x.shape)  # a new contiguous array, like np.sort's
