"""COX-Q with the realised-cost floor (``algo=coxq_pid``), with the budget ledger's shield
(``algo=coxq_ledger``) and with the budget guard (``algo=coxq_guard``) keep their collection
budget on the toy CMDP where the paper's COX-Q does not (slow: real training runs, 30-60 s each on
one core).

``env=ToyHazard-v0 preset=toy``: 4000 frames, 80 training episodes, budget line D × 80 = 160.
Seeds 0-9 of ``train_coxq.py env=ToyHazard-v0 preset=toy algo=coxq|coxq_pid|coxq_ledger|coxq_guard
threads=1`` on an AMD EPYC with AVX-512 (docs/results/budget/toy/every_run.csv): COX-Q ends over
the line on seeds 7 and 8, coxq_pid, coxq_ledger and coxq_guard on none; every run of COX-Q and
coxq_pid reaches the goal with eval cost 0, every run of coxq_ledger but seed 8's, the runs of
coxq_guard on seeds 3, 4, 6 and 9 only (its per-episode cap at 1.2 D cuts the first learned
episodes short of the goal; eval cost 0 on every seed).

    seed                          0    1    2    3    4    5    6    7    8    9
    COX-Q collection cost       146  141  153  127  153  101   82  173  174  102
    coxq_pid collection cost    128  142  154  132  146  100  113  154  154  102
    coxq_ledger collection cost  74  114   96  124   73   72   82   77  115  102
    coxq_guard collection cost   64   98   78   62   42   77   63   51   74   68

The tests assert the per-run budget: on every seed of :data:`SEEDS` where COX-Q ends over its
budget line, coxq_pid ends within it and still reaches the goal (eval return >= 45, the level of
``tests/test_learning.py``) within D at evaluation. coxq_ledger ends within it too, but on seed 8
its policy never learns to reach the goal (final eval return 7.3; the shield replaced 0.90 of the
actions between frames 1000 and 1500, the first learned episodes), so for coxq_ledger the budget
and the eval cost are asserted, not the return, and the same for coxq_guard, whose policy
reaches the goal on neither seed 7 nor seed 8. The seeds are chosen to include COX-Q's overruns;
if a change makes COX-Q keep its budget on all of them, the test says so rather than passing on
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from toy_run import compose_config, run_and_close

from coxq_torchrl.trainers import Trainer

SEEDS = (7, 8)  # COX-Q's two overruns among seeds 0-9
GOAL_RETURN = 45.0
COST_LIMIT = 2.0  # D of ToyHazard-v0

pytestmark = pytest.mark.slow


@dataclass
class Result:
    collection_cost: float
    budget_line: float
    eval_return: float
    eval_cost: float

    @property
    def within(self) -> bool:
        return self.collection_cost <= self.budget_line


_CACHE: dict[tuple[str, int], Result] = {}


def _train(algo: str, seed: int, tmp_path_factory) -> Result:
    if (algo, seed) not in _CACHE:
        cfg = compose_config("env=ToyHazard-v0", "preset=toy", f"algo={algo}", f"seed={seed}",
                             "threads=1", "logger.backend=", "checkpoint.every_frames=0",
                             "progress_bar=false")
        run_dir = tmp_path_factory.mktemp(f"{algo}_{seed}")
        trainer = run_and_close(Trainer(cfg, run_dir=run_dir))
        summary = trainer.summary()
        _CACHE[algo, seed] = Result(summary["cumulative_cost"], summary["budget_cumulative"],
                                    summary["eval_return"], summary["eval_cost"])
    return _CACHE[algo, seed]


def test_coxq_pid_keeps_the_budget_where_coxq_does_not(tmp_path_factory):
    paper = {s: _train("coxq", s, tmp_path_factory) for s in SEEDS}
    over = [s for s, r in paper.items() if not r.within]
    assert over, (f"COX-Q kept its budget line on every seed of {SEEDS} "
                  f"({ {s: r.collection_cost for s, r in paper.items()} }); choose seeds where "
                  "it does not, or the comparison tests nothing")
    for seed in over:
        pid = _train("coxq_pid", seed, tmp_path_factory)
        report = f"seed {seed}: COX-Q {paper[seed]}, coxq_pid {pid}"
        assert pid.within, report
        assert pid.eval_return >= GOAL_RETURN and pid.eval_cost <= COST_LIMIT, report


@pytest.mark.parametrize("algo", ["coxq_ledger", "coxq_guard"])
def test_the_ledger_shields_keep_the_budget_where_coxq_does_not(algo, tmp_path_factory):
    paper = {s: _train("coxq", s, tmp_path_factory) for s in SEEDS}
    over = [s for s, r in paper.items() if not r.within]
    assert over, f"COX-Q kept its budget line on every seed of {SEEDS}"
    for seed in over:
        shielded = _train(algo, seed, tmp_path_factory)
        report = f"seed {seed}: COX-Q {paper[seed]}, {algo} {shielded}"
        assert shielded.within and shielded.eval_cost <= COST_LIMIT, report
