"""The metrics a training run logs: one table of names and formulas, and their bookkeeping.

``METRICS`` is the single source: the trainer logs exactly these keys, ``docs/METRICS.md``
shows this table (a test keeps the two equal), and ``coxq-plot`` reads them back.
Every value is logged against the number of collected transitions ("frames").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tensordict import TensorDictBase

__all__ = [
    "COST_FLOOR_METRICS",
    "SHIELD_METRICS",
    "MAY_BE_UNDEFINED",
    "METRICS",
    "TrainMetrics",
    "loss_metrics",
    "metrics_table_markdown",
]

# name -> (when it is logged, formula / meaning)
METRICS: dict[str, tuple[str, str]] = {
    "train/episode_return": (
        "log", "mean `episode_reward` of the training episodes that ended since the last log"),
    "train/episode_cost": (
        "log", "mean `episode_cost` of the training episodes that ended since the last log"),
    "train/episodes": ("log", "number of training episodes ended so far"),
    "train/cumulative_cost": ("log", "Σ cost of every collected transition so far"),
    "train/cost_rate": ("log", "train/cumulative_cost / frames (mean cost per transition)"),
    "train/budget_cumulative": (
        "log", "D × train/episodes: the collection budget line to compare cumulative cost with"),
    "train/shielded_frac": (
        "log", "algo.shield only: fraction of policy steps since the last log whose action "
        "EpisodeBudgetShield replaced (episode's running cost ≥ ρ D)"),
    "eval/return": ("eval", "mean return of `eval.episodes` deterministic episodes"),
    "eval/cost": ("eval", "mean episodic cost of the same episodes"),
    "eval/episode_length": ("eval", "mean length of the same episodes"),
    "constraint/lambda": ("log", "Lagrange multiplier λ after the last update"),
    "constraint/q_cost_cvar": (
        "log", "mean Q_c^CVaR(s, a) over the last update's batch (buffer actions)"),
    "constraint/cost_limit_q": (
        "log", "d, the limit on the Q scale: algo.q_cost_limit when set, else (D / T) / (1 − γ)"),
    "constraint/lambda_floor": (
        "log", "algo.cost_floor only: CollectionCostFloor's λ_floor = max(0, Kp e + I) after the "
        "last collected batch"),
    "constraint/recent_episode_cost": (
        "log", "algo.cost_floor only: Ĵ, the mean cost of the last W collected transitions × "
        "the mean length of recent training episodes"),
    "constraint/penalty_weight": (
        "log", "mean actor penalty weight max(0, λ + c (Q_c^CVaR(s, a) − d)) in the last update"),
    "cox/delta": ("log", "exploration radius δ after the last collected step"),
    "cox/recent_cost": ("log", "CostRecentBudget's c̄: recent-window mean cost / (1 − γ)"),
    "cox/cap_violated_frac": (
        "log", "fraction of policy steps since the last log with Q_c^CVaR(s, tanh μ) ≥ d"),
    "cox/mgda_active_frac": (
        "log", "fraction of policy steps since the last log where Policy-MGDA changed v"),
    "cox/eta_mean": ("log", "mean step size η over policy steps since the last log"),
    "cox/shift_norm_mean": ("log", "mean ‖μ_E − μ_T‖_{Σ⁻¹} over policy steps since the last log"),
    "loss/actor": ("log", "loss_actor of the last update"),
    "loss/qvalue": ("log", "loss_qvalue (reward critics) of the last update"),
    "loss/cost_qvalue": ("log", "loss_cost_qvalue (cost critics) of the last update"),
    "loss/alpha": ("log", "loss_alpha of the last update"),
    "loss/lagrangian": ("log", "loss_lagrangian of the last update"),
    "loss/entropy": ("log", "−mean log π(ã|s) in the last update"),
    "loss/alpha_value": ("log", "entropy temperature α after the last update"),
    "loss/q_reward": ("log", "mean Q_r^mean(s, a) over the last update's batch"),
    "time/fps": ("log", "collected transitions per second of wall time since the last log"),
    "time/collect_s": ("log", "seconds spent collecting since the start"),
    "time/update_s": ("log", "seconds spent in gradient updates since the start"),
    "time/eval_s": ("log", "seconds spent evaluating since the start"),
    "time/updates": ("log", "gradient updates done so far"),
}

# Metrics that have no value in some log intervals (no training episode ended, no policy step
# with exploration diagnostics since the last log, an empty budget window in this process):
# they are not written then, a gap in their CSV. Any other non-finite metric stops training.
MAY_BE_UNDEFINED = frozenset({
    "train/episode_return",
    "train/episode_cost",
    "cox/cap_violated_frac",
    "cox/mgda_active_frac",
    "cox/eta_mean",
    "cox/shift_norm_mean",
    "cox/recent_cost",
    "train/shielded_frac",
})

# Logged only by runs with algo.cost_floor.enabled=true (CollectionCostFloor).
COST_FLOOR_METRICS = frozenset({"constraint/lambda_floor", "constraint/recent_episode_cost"})
# Logged only by runs with algo.shield.enabled=true (EpisodeBudgetShield).
SHIELD_METRICS = frozenset({"train/shielded_frac"})

_LOSS_KEYS = {
    "loss_actor": "loss/actor",
    "loss_qvalue": "loss/qvalue",
    "loss_cost_qvalue": "loss/cost_qvalue",
    "loss_alpha": "loss/alpha",
    "loss_lagrangian": "loss/lagrangian",
    "entropy": "loss/entropy",
    "alpha": "loss/alpha_value",
    "q_reward": "loss/q_reward",
    "lambda": "constraint/lambda",
    "q_cost_cvar": "constraint/q_cost_cvar",
    "penalty_weight": "constraint/penalty_weight",
}


def metrics_table_markdown() -> str:
    """The metrics table as Markdown (what ``docs/METRICS.md`` contains)."""
    lines = ["| metric | logged | definition |", "|---|---|---|"]
    for name, (when, formula) in METRICS.items():
        lines.append(f"| `{name}` | {when} | {formula} |")
    return "\n".join(lines) + "\n"


@dataclass
class TrainMetrics:
    """Running sums between two logs, and the totals a checkpoint must keep."""

    cumulative_cost: float = 0.0
    episodes: int = 0
    # since the last log
    returns: list[float] = field(default_factory=list)
    costs: list[float] = field(default_factory=list)
    policy_steps: int = 0
    violated: float = 0.0
    mgda: float = 0.0
    eta: float = 0.0
    shift: float = 0.0
    shield_steps: int = 0
    shielded: float = 0.0

    def observe_batch(self, batch: TensorDictBase) -> None:
        """Account one collected batch (any batch shape; diagnostics only where present)."""
        self.cumulative_cost += float(batch.get(("next", "cost")).sum())
        done = batch.get(("next", "done")).squeeze(-1)
        if done.any():
            self.returns += batch.get(("next", "episode_reward")).squeeze(-1)[done].tolist()
            self.costs += batch.get(("next", "episode_cost")).squeeze(-1)[done].tolist()
            self.episodes += int(done.sum())
        if ("cox", "eta") in batch.keys(True):
            self.policy_steps += batch.numel()
            self.violated += float(batch.get(("cox", "cap_violated")).float().sum())
            self.mgda += float(batch.get(("cox", "mgda_active")).float().sum())
            self.eta += float(batch.get(("cox", "eta")).sum())
            self.shift += float(batch.get(("cox", "shift_norm")).sum())
        if "shielded" in batch.keys():
            self.shield_steps += batch.numel()
            self.shielded += float(batch.get("shielded").float().sum())

    def flush(self, frames: int, episode_cost_limit: float) -> dict[str, float]:
        """The ``train/`` and ``cox/`` step metrics, then reset the since-last-log sums."""
        nan = math.nan
        out = {
            "train/episode_return": sum(self.returns) / len(self.returns) if self.returns else nan,
            "train/episode_cost": sum(self.costs) / len(self.costs) if self.costs else nan,
            "train/episodes": float(self.episodes),
            "train/cumulative_cost": self.cumulative_cost,
            "train/cost_rate": self.cumulative_cost / max(frames, 1),
            "train/budget_cumulative": episode_cost_limit * self.episodes,
        }
        n = self.policy_steps
        out.update({
            "cox/cap_violated_frac": self.violated / n if n else nan,
            "cox/mgda_active_frac": self.mgda / n if n else nan,
            "cox/eta_mean": self.eta / n if n else nan,
            "cox/shift_norm_mean": self.shift / n if n else nan,
            "train/shielded_frac": self.shielded / self.shield_steps if self.shield_steps else nan,
        })
        self.returns, self.costs = [], []
        self.policy_steps, self.violated, self.mgda, self.eta, self.shift = 0, 0.0, 0.0, 0.0, 0.0
        self.shield_steps, self.shielded = 0, 0.0
        return out

    def state_dict(self) -> dict:
        return dict(vars(self))

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)


def loss_metrics(loss_out: TensorDictBase) -> dict[str, float]:
    """The ``loss/`` and ``constraint/`` metrics from one loss output."""
    return {name: float(loss_out.get(key)) for key, name in _LOSS_KEYS.items() if key in loss_out}


