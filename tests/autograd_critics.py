"""The loss's critics behind the plain critic interface, so that ``COXExplorationModule``
differentiates them by autograd instead of the loss's hand-written ensemble backward: shared by
the exploration tests."""


class AutogradCritics:
    """The loss's critics behind the plain interface: the module differentiates them by autograd."""

    def __init__(self, loss):
        self._loss = loss
        for name in ("cvar_fraction", "penalty_coef", "num_quantiles", "num_qvalue_nets"):
            setattr(self, name, getattr(loss, name))

    @property
    def multiplier(self):
        return self._loss.multiplier

    @property
    def q_cost_limit(self):
        return self._loss.q_cost_limit

    def critic_quantiles(self, tensordict, action=None, *, signal):
        return self._loss.critic_quantiles(tensordict, action, signal=signal)
