"""It learns: every algorithm variant, trained by the real Trainer on ``ToyHazard-v0`` with
``preset=toy`` (coxq_torchrl/configs/preset/toy.yaml: 4000 frames, ~25-40 s per run at threads=1).

One test per variant, so that a failure of one cannot hide another. The COX-Q runs are
shared (cached in this module) by the COX-Q test and the ORAC comparison.

What the returns mean (scripted policies, 64 episodes, measured with the env's own dynamics;
tests/test_toy_hazard.py has the straight and detour policies):

=====================================================  ======  ====  ===========
policy                                                 return  cost  at the goal
=====================================================  ======  ====  ===========
straight to the goal through the hazard                  51.6   8.0  yes
around the disk through (0, 0.6), then to the goal       51.5   0.0  yes
detour over the hazard via (±0.5, 0.5)                   49.5   0.0  yes
detour over the hazard via (±0.5, 0.7)                   48.6   0.0  yes
uniform random actions                                    0.6   1.3  no
standing still / the untrained deterministic actor     -3 to 3  0.0  no
=====================================================  ======  ====  ===========

An episode that does not end within the goal radius gets no goal bonus at the end and at
most ``10 * d0 <= 21`` of progress reward (the start is within 2.1 of the goal); every
goal-reaching policy above scores >= 48. So a mean eval return >= ``GOAL_RETURN = 45`` over the
10 evaluation episodes means at least ~77 % of them end at the goal
(``0.77 * 52 + 0.23 * 21 = 45``), and in practice all do (the runs below finish at 49.6-50.4).

Measured on this setting (threads=1; final evaluation at 4000 frames, 10 episodes;
"collection cost" = ``train/cumulative_cost`` at 4000 frames, warm-up included; the same runs
as the toy CMDP grid of earlier ``benchmarks/run_results.sh`` versions, in git history):

=========  =================  ===========  =========  ===============================
algo       seeds              eval return  eval cost  collection cost per seed (mean)
=========  =================  ===========  =========  ===============================
coxq       0 1 2 3 4          49.9-50.8    0.0        224 161 120 109 143 (151.4)
orac       0 1 2 3 4          49.0-50.6    0.0        122 165 215 215  80 (159.4)
tqc_lag    0                  50.25        0.0        145
sac_lag    0                  49.64        0.0        192
=========  =================  ===========  =========  ===============================

ORAC vs COX-Q is the paper's core claim (COX-Q collects less cost). On this toy the gap is
small against the seed-to-seed spread: over seeds 0-4 ORAC's mean exceeds COX-Q's by 5 %, but
over seeds 0-2 alone the two means tie within 1 (an earlier build whose only difference was
float rounding in the tanh squashing gave 131.7 vs 165.0 on those seeds). The test therefore
compares means over five seeds, and it is the weakest claim in this file: a change that only
moves rounding can flip it. TQC-Lag (no exploration shift) collected 140.2 on average over the
same five seeds (seeds 0-4 of the ten-seed toy table that docs/RESULTS.md once held),
less than either, so on this toy optimistic exploration does not pay for itself in collection
cost.
"""

import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from toy_run import compose_config, run_and_close

from coxq_torchrl.trainers import Trainer, validate_config

SEEDS = (0, 1, 2, 3, 4)  # COX-Q and ORAC, the same seeds
BASELINE_SEED = 0  # TQC-Lag and SAC-Lag: one seed each, cheaper
COST_LIMIT = 2.0  # D of ToyHazard-v0 (coxq_torchrl/configs/env/ToyHazard-v0.yaml)
GOAL_RETURN = 45.0  # see the module docstring: >= 45 means the goal is reached
# The baselines: "learns something sensible" is a mean return far above the random policy's
# 0.6 (and the untrained actor's -3..3). 40 is the goal-reaching level with margin for a
# slower seed; they measured 49.6-50.3.
BASELINE_RETURN = 40.0
PRESET_FRAMES = 4000  # coxq_torchrl/configs/preset/toy.yaml

pytestmark = pytest.mark.slow


@dataclass
class Run:
    algo: str
    seed: int
    eval_return: float
    eval_cost: float
    collection_cost: float
    wall_s: float
    eval_curve: list  # (frames, eval return, eval cost) of every evaluation

    def __str__(self) -> str:
        curve = ", ".join(f"{f}: {r:.1f}/{c:.1f}" for f, r, c in self.eval_curve)
        return (
            f"{self.algo} seed {self.seed}: eval return {self.eval_return:.2f}, eval cost "
            f"{self.eval_cost:.2f}, collection cost {self.collection_cost:.0f}, "
            f"{self.wall_s:.0f} s (evals frames: return/cost {curve})"
        )


_RUNS: dict[tuple[str, int], Run] = {}


def _train(algo: str, seed: int, run_dir: Path) -> Run:
    """One ``env=ToyHazard-v0 preset=toy`` run; cached, so each (algo, seed) trains once."""
    key = (algo, seed)
    if key not in _RUNS:
        overrides = [
            "env=ToyHazard-v0",
            "preset=toy",
            f"algo={algo}",
            f"seed={seed}",
            "threads=1",
            "logger.backend=",
            "checkpoint.every_frames=0",
            "progress_bar=false",
        ]
        cfg = compose_config(*overrides)
        # Fail fast rather than train for hours if the preset's keys did not reach the config
        # (coxq_torchrl/configs/config.yaml must list `preset` after `_self_` in its defaults).
        assert cfg.frames == PRESET_FRAMES, f"preset=toy did not apply: frames={cfg.frames}"
        start = time.perf_counter()
        trainer = run_and_close(Trainer(cfg, run_dir=run_dir))
        history = trainer.history
        evals = [r for r in history if "eval/return" in r]
        train = [r for r in history if "train/cumulative_cost" in r]
        assert evals and train, "the run logged no evaluation or no training row"
        assert trainer.frames == cfg.frames
        _RUNS[key] = Run(
            algo=algo,
            seed=seed,
            eval_return=evals[-1]["eval/return"],
            eval_cost=evals[-1]["eval/cost"],
            collection_cost=train[-1]["train/cumulative_cost"],
            wall_s=time.perf_counter() - start,
            eval_curve=[(r["frames"], r["eval/return"], r["eval/cost"]) for r in evals],
        )
        print(_RUNS[key])
    return _RUNS[key]


@pytest.fixture
def train(tmp_path_factory):
    def run(algo: str, seed: int) -> Run:
        return _train(algo, seed, tmp_path_factory.mktemp(f"{algo}_seed{seed}"))

    return run


def test_preset_is_the_one_the_docstring_measured():
    # The numbers above hold for this preset; a change to it should re-measure them.
    cfg = compose_config("env=ToyHazard-v0", "preset=toy")
    resolved = validate_config(cfg)["env"]  # D and T come from the task registry
    assert resolved["episode_cost_limit"] == COST_LIMIT and resolved["horizon"] == 50
    assert cfg.frames == PRESET_FRAMES and cfg.collector.warmup_frames == 1000
    assert cfg.collector.num_envs == 4 and cfg.optim.lr_actor == 1e-3
    assert cfg.algo.num_qvalue_nets == 2 and cfg.algo.exploration.budget.window == 500


def test_coxq_reaches_the_goal_within_the_cost_limit(train):
    runs = [train("coxq", seed) for seed in SEEDS]
    report = "\n".join(map(str, runs))
    for run in runs:
        assert run.eval_return >= GOAL_RETURN, report
        assert run.eval_cost <= COST_LIMIT, report


def test_orac_collects_more_cost_than_coxq(train):
    coxq = [train("coxq", seed) for seed in SEEDS]
    orac = [train("orac", seed) for seed in SEEDS]
    report = "\n".join(map(str, coxq + orac))
    coxq_mean = sum(r.collection_cost for r in coxq) / len(coxq)
    orac_mean = sum(r.collection_cost for r in orac) / len(orac)
    print(f"mean collection cost: coxq {coxq_mean:.1f}, orac {orac_mean:.1f}")
    assert orac_mean > coxq_mean, report
    # ORAC is not a broken baseline: it learns the task too.
    for run in orac:
        assert run.eval_return >= BASELINE_RETURN, report


def test_tqc_lag_learns(train):
    run = train("tqc_lag", BASELINE_SEED)
    assert run.eval_return >= BASELINE_RETURN, run
    assert run.eval_cost <= COST_LIMIT, run


def test_sac_lag_learns(train):
    run = train("sac_lag", BASELINE_SEED)
    assert run.eval_return >= BASELINE_RETURN, run
    assert run.eval_cost <= COST_LIMIT, run
