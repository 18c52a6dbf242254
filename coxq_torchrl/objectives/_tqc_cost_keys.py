"""The tensordict keys of :class:`~coxq_torchrl.objectives.TQCCostLoss`: what it reads, writes."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives import TQCLoss

__all__ = ["CostLossKeys"]


class CostLossKeys:
    """Mixin of a cost-aware TQC loss: the ``cost`` key, ``in_keys`` and ``out_keys``."""

    @dataclass
    class _AcceptedKeys(TQCLoss._AcceptedKeys):
        """Tensordict keys of the loss; set with ``loss.set_keys(name=key)``.

        Adds to SAC/TQC's keys:

        Attributes:
            cost (NestedKey): the per-step cost under ``"next"``. Defaults to ``"cost"``.
        """

        cost: NestedKey = "cost"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        # Flatten ("next", ("agent", "cost")) into ("next", "agent", "cost").
        keys = {unravel_key(k) for k in self._in_keys}
        keys.add(unravel_key(("next", self.tensor_keys.cost)))
        # SACLoss's constructor sets keys before the cost critic exists.
        if "cost_qvalue_network" in self._modules:
            keys.update(unravel_key(k) for k in self.cost_qvalue_network.in_keys)
        self._in_keys = sorted(keys, key=str)

    @property
    def out_keys(self) -> list[str]:
        if self._out_keys is None:
            self._out_keys = [
                "loss_actor",
                "loss_qvalue",
                "loss_cost_qvalue",
                "loss_alpha",
                "loss_lagrangian",
                "alpha",
                "entropy",
                "lambda",
                "q_reward",
                "q_cost_cvar",
                "penalty_weight",
            ]
        return self._out_keys

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values
