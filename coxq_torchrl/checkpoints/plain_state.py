"""A checkpoint's state as tensors and plain data only, so that it loads with
``torch.load(..., weights_only=True)``.

Unpickling an arbitrary object can run code (its ``__reduce__``), so a run directory someone
shares must never be read with ``weights_only=False``. PyTorch's weights-only loader accepts
tensors, ``dict``/``OrderedDict``/``list``/``tuple``, ``int``/``float``/``bool``/``str``/
``bytes``/``None`` and torch's own dtypes and sizes. The trainer's state also holds a few other
objects; :func:`encode` writes each as a tagged ``dict`` of such values and :func:`decode`
builds it back:

* ``numpy.ndarray`` and NumPy scalars (NumPy's RNG state, the navigation tasks' episode state),
* ``TensorDict`` (the collector's carried step),
* TorchRL's ``Bounded`` spec (the actor's action spec),
* MuJoCo's ``MjData`` (the MuJoCo tasks' full physics state, as MuJoCo's own byte
  serialisation, which holds numbers only).

Anything else is refused when the checkpoint is written (a ``TypeError`` naming where it is),
rather than pickled.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np
import torch

__all__ = ["TAG", "decode", "encode"]

TAG = "__coxq_type__"  # the key that marks an encoded object


def _is_mjdata(obj: Any) -> bool:
    # By name: encoding must not import MuJoCo for the tasks that do not use it.
    cls = type(obj)
    return cls.__name__ == "MjData" and cls.__module__.startswith("mujoco")


def encode(obj: Any, where: str = "state") -> Any:
    """``obj`` with every non-plain value replaced by its tagged plain form.

    Raises:
        TypeError: a value of another type (named with its path, e.g. ``state.env_state``).

    Examples:
        >>> import numpy as np
        >>> encode({"rng": ("MT19937", np.array([1, 2], dtype=np.uint32))})["rng"][1]
        {'__coxq_type__': 'ndarray', 'dtype': '<u4', 'data': tensor([1, 2], dtype=torch.uint32)}
    """
    from tensordict import TensorDictBase
    from torchrl.data import Bounded

    if obj is None or isinstance(obj, (bool, int, float, str, bytes, torch.Tensor)):
        return obj
    if isinstance(obj, (torch.dtype, torch.device, torch.Size)):
        return obj
    if isinstance(obj, dict):
        if TAG in obj:
            raise TypeError(f"{where} has a key {TAG!r}, which checkpoints reserve.")
        items = ((k, encode(v, f"{where}.{k}")) for k, v in obj.items())
        return OrderedDict(items) if isinstance(obj, OrderedDict) else dict(items)
    if isinstance(obj, (list, tuple)) and type(obj) in (list, tuple):
        out = [encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return out if isinstance(obj, list) else tuple(out)
    if isinstance(obj, np.ndarray):
        if not obj.dtype.isnative or obj.dtype.kind not in "biufc":
            raise TypeError(f"{where}: a NumPy array of dtype {obj.dtype} cannot be checkpointed "
                            f"as a tensor (numbers in native byte order only).")
        return {TAG: "ndarray", "dtype": obj.dtype.str,
                "data": torch.from_numpy(np.ascontiguousarray(obj)).clone()}
    if isinstance(obj, np.generic):
        return {TAG: "numpy_scalar", "dtype": obj.dtype.str, "value": obj.item()}
    if isinstance(obj, TensorDictBase):
        td = obj.to_tensordict() if type(obj).__name__ != "TensorDict" else obj
        items = {}
        for key, value in td.items():
            if not isinstance(value, (torch.Tensor, TensorDictBase)):
                raise TypeError(f"{where}.{key}: a TensorDict entry of type "
                                f"{type(value).__name__} cannot be checkpointed.")
            items[key] = encode(value, f"{where}.{key}")
        return {TAG: "tensordict", "batch_size": list(td.batch_size),
                "device": None if td.device is None else str(td.device), "items": items}
    if isinstance(obj, Bounded):
        return {TAG: "bounded_spec", "low": obj.space.low.clone(), "high": obj.space.high.clone(),
                "shape": list(obj.shape), "dtype": obj.dtype, "device": str(obj.device)}
    if _is_mjdata(obj):
        return {TAG: "mjdata", "bytes": obj.__getstate__()}
    raise TypeError(
        f"{where} is a {type(obj).__module__}.{type(obj).__qualname__}, which a checkpoint "
        f"cannot hold (tensors, plain Python data, NumPy arrays, TensorDicts, Bounded specs "
        f"and MuJoCo's MjData only)."
    )


def decode(obj: Any, where: str = "state") -> Any:
    """The objects :func:`encode` replaced, built back from their plain form.

    Raises:
        ValueError: an encoded entry of an unknown kind (named with its path).

    Examples:
        >>> decode(encode({"x": np.float32(0.5)}))["x"].dtype
        dtype('float32')
    """
    if isinstance(obj, dict):
        kind = obj.get(TAG)
        if kind is None:
            items = ((k, decode(v, f"{where}.{k}")) for k, v in obj.items())
            return OrderedDict(items) if isinstance(obj, OrderedDict) else dict(items)
        return _decode_tagged(kind, obj, where)
    if isinstance(obj, list):
        return [decode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, tuple):
        return tuple(decode(v, f"{where}[{i}]") for i, v in enumerate(obj))
    return obj


def _decode_tagged(kind: str, obj: dict[str, Any], where: str) -> Any:
    if kind == "ndarray":
        return obj["data"].numpy().astype(np.dtype(obj["dtype"]), copy=True)
    if kind == "numpy_scalar":
        return np.dtype(obj["dtype"]).type(obj["value"])
    if kind == "tensordict":
        from tensordict import TensorDict

        items = {k: decode(v, f"{where}.{k}") for k, v in obj["items"].items()}
        return TensorDict(items, batch_size=obj["batch_size"], device=obj["device"])
    if kind == "bounded_spec":
        from torchrl.data import Bounded

        return Bounded(low=obj["low"], high=obj["high"], shape=torch.Size(obj["shape"]),
                       dtype=obj["dtype"], device=obj["device"])
    if kind == "mjdata":
        import mujoco

        data = mujoco.MjData.__new__(mujoco.MjData)
        data.__setstate__(obj["bytes"])
        return data
    raise ValueError(f"{where} is an encoded entry of unknown kind {kind!r}; known: ndarray, "
                     f"numpy_scalar, tensordict, bounded_spec, mjdata.")
