"""Argument checks of :class:`~coxq_torchrl.objectives.TQCCostLoss` and the losses built on it.

Every check runs before the critics are copied, so a bad argument fails fast with a
``ValueError`` naming the parameter, the value received and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from coxq_torchrl.functional.bounds import cvar_tail_size
from coxq_torchrl.objectives.multiplier import LagrangeMultiplier

__all__ = [
    "SAC_POINT_CRITICS",
    "CheckedArguments",
    "check_arguments",
    "positive_int",
    "reject_fixed",
]

# SAC's critics as TQCCostLoss options, shared by SACLagLoss and CALLoss: two point reward
# critics whose target is the smaller of the two target critics (clipped double-Q: the top
# one of the two pooled atoms dropped), the smaller live one in the actor, point cost critics
# with the whole distribution as CVaR (one quantile each: the critics' mean), squared errors.
SAC_POINT_CRITICS = MappingProxyType({
    "num_qvalue_nets": 2,
    "num_quantiles": 1,
    "top_quantiles_to_drop_per_net": 0,
    "bottom_cost_quantiles_to_drop_per_net": 0,
    "reward_atoms_to_drop": 1,
    "cvar_fraction": 1.0,
    "critic_loss_type": "mse",
    "actor_reward_reduction": "min",
})


def positive_int(name: str, value: object, minimum: int = 1) -> int:
    """``value`` if it is an integer (not a bool) ``>= minimum``, else a ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return value


def reject_fixed(loss: str, fixed: Iterable[str], kwargs: Mapping[str, object], why: str) -> None:
    """Refuse keyword arguments that a loss configured from ``TQCCostLoss`` sets itself.

    Examples:
        >>> reject_fixed("SACLagLoss", ("kappa", "num_quantiles"), {"kappa": 2.0}, "point critics")
        Traceback (most recent call last):
        ...
        ValueError: SACLagLoss fixes ['kappa'] (point critics); use TQCCostLoss to choose them.
    """
    bad = sorted(set(fixed).intersection(kwargs))
    if bad:
        raise ValueError(f"{loss} fixes {bad} ({why}); use TQCCostLoss to choose them.")


def pooled_drop(
    per_net_name: str,
    per_net: int,
    total_name: str,
    total: int | None,
    nets: int,
    quantiles: int,
) -> int:
    """How many pooled target atoms are dropped: ``per_net × nets``, or ``total`` if given."""
    positive_int(per_net_name, per_net, 0)
    if total is None:
        total, name = per_net * nets, f"{per_net_name} x nets"
    else:
        positive_int(total_name, total, 0)
        if per_net:
            raise ValueError(
                f"give {per_net_name} (got {per_net!r}) or {total_name} (got {total!r}), "
                f"not both."
            )
        name = total_name
    if total >= nets * quantiles:
        raise ValueError(
            f"{name} = {total} drops every one of the {nets} x {quantiles} = "
            f"{nets * quantiles} pooled atoms; at least one must remain."
        )
    return total


@dataclass(frozen=True)
class CheckedArguments:
    """The constructor arguments that the checks complete or convert."""

    num_qvalue_nets: int
    num_cost_qvalue_nets: int
    num_quantiles: int
    reward_drop: int
    cost_drop: int
    cost_target_clamp: tuple[float, float] | None
    lagrange: LagrangeMultiplier


def _check_choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        quoted = [repr(a) for a in allowed]
        names = f"{', '.join(quoted[:-1])} or {quoted[-1]}"
        raise ValueError(f"{name} must be {names}, got {value!r}.")


def _check_clamp(cost_target_clamp: object) -> tuple[float, float] | None:
    if cost_target_clamp is None:
        return None
    ok = (
        isinstance(cost_target_clamp, (tuple, list))
        and len(cost_target_clamp) == 2
        and all(isinstance(x, (int, float)) and math.isfinite(x) for x in cost_target_clamp)
        and cost_target_clamp[0] <= cost_target_clamp[1]
    )
    if not ok:
        raise ValueError(
            f"cost_target_clamp must be None or a pair (lo, hi) with lo <= hi, got "
            f"{cost_target_clamp!r}."
        )
    return float(cost_target_clamp[0]), float(cost_target_clamp[1])


def check_arguments(
    *,
    q_cost_limit: float,
    num_qvalue_nets: int,
    num_cost_qvalue_nets: int | None,
    num_quantiles: int,
    top_quantiles_to_drop_per_net: int,
    bottom_cost_quantiles_to_drop_per_net: int,
    reward_atoms_to_drop: int | None,
    cost_atoms_to_drop: int | None,
    cvar_fraction: float,
    penalty_coef: float,
    penalty_weight: str,
    multiplier: str,
    lambda_init: float,
    lambda_max: float,
    log_lambda_min: float | None,
    cost_target_clamp: tuple[float, float] | None,
    cost_target_action: str,
    kappa: float,
    critic_loss_type: str,
    actor_reward_reduction: str,
    write_priority: bool,
    reduction: str,
) -> CheckedArguments:
    """Check ``TQCCostLoss``'s arguments (see its docstring) and build its multiplier."""
    num_qvalue_nets = positive_int("num_qvalue_nets", num_qvalue_nets)
    if num_cost_qvalue_nets is None:
        num_cost_qvalue_nets = num_qvalue_nets
    num_cost_qvalue_nets = positive_int("num_cost_qvalue_nets", num_cost_qvalue_nets)
    num_quantiles = positive_int("num_quantiles", num_quantiles)
    reward_drop = pooled_drop(
        "top_quantiles_to_drop_per_net",
        top_quantiles_to_drop_per_net,
        "reward_atoms_to_drop",
        reward_atoms_to_drop,
        num_qvalue_nets,
        num_quantiles,
    )
    cost_drop = pooled_drop(
        "bottom_cost_quantiles_to_drop_per_net",
        bottom_cost_quantiles_to_drop_per_net,
        "cost_atoms_to_drop",
        cost_atoms_to_drop,
        num_cost_qvalue_nets,
        num_quantiles,
    )
    _check_choice("critic_loss_type", critic_loss_type, ("quantile_huber", "mse"))
    _check_choice("actor_reward_reduction", actor_reward_reduction, ("mean", "min"))
    if not isinstance(write_priority, bool):
        raise ValueError(f"write_priority must be a bool, got {write_priority!r}.")
    try:
        cvar_tail_size(num_quantiles, cvar_fraction)
    except ValueError as err:  # name the constructor's parameter, not the helper's
        raise ValueError(f"cvar_fraction must be in (0, 1], got {cvar_fraction!r}.") from err
    if not (isinstance(q_cost_limit, (int, float)) and math.isfinite(q_cost_limit)):
        raise ValueError(f"q_cost_limit must be a finite number >= 0, got {q_cost_limit!r}.")
    if q_cost_limit < 0:
        raise ValueError(
            f"q_cost_limit must be >= 0 (it is a limit on expected discounted cost), got "
            f"{q_cost_limit!r}."
        )
    if not penalty_coef >= 0:
        raise ValueError(f"penalty_coef must be >= 0, got {penalty_coef!r}.")
    _check_choice("penalty_weight", penalty_weight, ("per_sample", "batch_mean"))
    _check_choice("multiplier", multiplier, ("log", "linear"))
    lagrange = LagrangeMultiplier(
        lambda_init,
        parametrisation=multiplier,
        lambda_max=lambda_max,
        log_lambda_min=log_lambda_min,
    )
    _check_choice("cost_target_action", cost_target_action, ("sample", "mean"))
    if not kappa > 0:
        raise ValueError(f"kappa must be > 0, got {kappa!r}.")
    cost_target_clamp = _check_clamp(cost_target_clamp)
    _check_choice("reduction", reduction, ("mean", "sum", "none"))
    return CheckedArguments(
        num_qvalue_nets=num_qvalue_nets,
        num_cost_qvalue_nets=num_cost_qvalue_nets,
        num_quantiles=num_quantiles,
        reward_drop=reward_drop,
        cost_drop=cost_drop,
        cost_target_clamp=cost_target_clamp,
        lagrange=lagrange,
    )
