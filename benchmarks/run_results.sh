#!/usr/bin/env bash
# Regenerates every number and figure of docs/RESULTS.md (see that page for the budgets).
# Usage: bash benchmarks/run_results.sh [OUT_DIR]   (default: results/)
#   PYTHON=...  the interpreter (default .venv/bin/python)
#   JOBS=N      jobs at a time (default 1; each uses threads=1, i.e. one core)
#   SKIP_COMPUTE=1  skip step 4 (the throughput benchmark; run it on an otherwise idle machine)
#   STEPS="6 8"  run only these steps (default: all of 1-10; step 0 always runs)
#   LAUNCHER="..."  hydra launcher overrides instead of joblib's (JOBS is then unused), e.g.
#                   each sweep as a Slurm job array (docs/SWEEPS.md):
#                   LAUNCHER="hydra/launcher=submitit_slurm hydra.launcher.partition=<partition>
#                   hydra.launcher.timeout_min=120"
# Steps 1-5 take about 3.5 h on one core (JOBS=1): Hopper 12 runs x 10-15 min, toy 40 runs x
# 20-40 s, and step 5's six-algorithm toy comparison (20 runs x 25-95 s, CAL and CPPO-PID 10
# runs x 30-60 s, docs/RESULTS.md §6). Step 6, the speed-limit grid, is 3 variants x 7
# algorithms x 10 seeds = 210 runs (about 15 core-hours): 150 off-policy runs of 2.5-4 min, 30
# CAL runs of 5-8 min, and 30 CPPO-PID runs of about 2 min (chain), 4.5 min (1D) and 12-16 min
# (2D, where PPO's KL early stop rarely fires), each timed two at a time on two cores; step 7,
# the Safe Velocity grid, is 2 tasks x 5 algorithms x 5 seeds = 50 runs of about 10 min, 5 runs
# of COX-Q with δ fixed and 5 with its cap on the mean cost bound (about 10.5 core-hours, timed
# two at a time on the 2-core AMD machine of docs/RESULTS.md §8); step 9, four COX-Q variants on
# SpeedLimit1D-v0 x 10 seeds and two on SpeedLimit2D-v0 x 5, is about 3 core-hours; step 10,
# five 100,000-frame Hopper runs (COX-Q, ORAC, TQC-Lag, SAC-Lag on seed 0, COX-Q on seed 1),
# about 1.7-1.9 core-hours each and 0.8 for SAC-Lag.
# Runs are seeded (python, numpy, torch, envs): the CSVs should not depend on JOBS or on the
# order of the jobs (checked on toy seed 0 and Hopper, docs/RESULTS.md §5); time/* always differ.
# They do depend on the CPU's kernels (AVX-512 and AVX2 builds round some products differently):
# compare runs made on one kind of machine.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-results}"
PY="${PYTHON:-.venv/bin/python}"
JOBS="${JOBS:-1}"
mkdir -p "$OUT"
STEPS="${STEPS:-1 2 3 4 5 6 7 8 9 10}"
step() { [[ " $STEPS " == *" $1 "* ]]; }

# 0. Version info of this checkout and interpreter.
mkdir -p docs/results
PYTHON="$PY" bash benchmarks/versions.sh | tee "$OUT/versions.txt" docs/results/versions.txt

if [[ -n "${LAUNCHER:-}" ]]; then
    read -ra LAUNCH <<< "$LAUNCHER"
else
    LAUNCH=(hydra/launcher=joblib "hydra.launcher.n_jobs=$JOBS")
fi
COMMON=(checkpoint.every_frames=0 progress_bar=false threads=1)

# 1. Ablation on Safe Velocity (SafetyHopperVelocity-v1, the default env) at a reduced budget:
#    3000 uniform-random frames, then 10,000 frames with one update each; seeds 0-3.
if step 1; then
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    seed=0,1,2,3 algo=coxq,orac,tqc_lag frames=13000 collector.warmup_frames=3000 \
    eval.every_frames=2500 eval.episodes=5 logger.log_every_frames=1000 "${COMMON[@]}" \
    hydra.sweep.dir="$OUT/hopper_ablation"
fi

# 2. The toy CMDP: four variants x ten seeds with the toy preset (4000 frames each).
if step 2; then
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=ToyHazard-v0 preset=toy algo=coxq,orac,tqc_lag,sac_lag seed=0,1,2,3,4,5,6,7,8,9 \
    "${COMMON[@]}" hydra.sweep.dir="$OUT/toy"
fi

# 3. Figures, summary.csv (per algo: mean, std, 95 % t-interval) and runs.csv (per seed).
#    Default grouping: runs whose configs differ only in the seed form one group (one per algo).
if step 3; then
"$PY" -m coxq_torchrl.analysis "$OUT/hopper_ablation" --out docs/results/hopper_ablation
"$PY" -m coxq_torchrl.analysis "$OUT/toy" --out docs/results/toy
#    The page's tables, from those summary.csv / runs.csv files.
"$PY" benchmarks/results_tables.py docs/results/hopper_ablation --per-run \
    > docs/results/hopper_ablation/tables.md
"$PY" benchmarks/results_tables.py docs/results/toy --per-run > docs/results/toy/tables.md
fi

# 4. Compute: training frames/s of the default config (eager, compiled; 1 and 2 threads) and
#    TorchRL's plain TQC loop on the same task, in one command.
if step 4 && [ -z "${SKIP_COMPUTE:-}" ]; then
    "$PY" benchmarks/bench_train_fps.py --frames 300 --torchrl-tqc | tee docs/results/compute.txt
fi

# 5. Six algorithms on the toy CMDP, seeds 0-4 (docs/RESULTS.md §6). The four COX-Q-family
#    algos with the toy preset (4000 frames); CAL and CPPO-PID with the settings of
#    tests/test_learning_baselines.py: CAL at the toy preset with a replay ratio of 2 (its own 10
#    takes five times as long) and the authors' 4 cost critics; CPPO-PID, on-policy, at 80,000
#    frames (rollouts of 2000 over 8 envs, constant lr, initial log std -1).
if step 5; then
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=ToyHazard-v0 preset=toy algo=coxq,orac,tqc_lag,sac_lag seed=0,1,2,3,4 \
    "${COMMON[@]}" hydra.sweep.dir="$OUT/toy6_offpolicy"
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=ToyHazard-v0 algo=cal preset=toy optim.utd=2 algo.cal.num_cost_qvalue_nets=4 \
    seed=0,1,2,3,4 "${COMMON[@]}" hydra.sweep.dir="$OUT/toy6_cal"
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=ToyHazard-v0 algo=cppo_pid frames=80000 collector.num_envs=8 \
    collector.frames_per_batch=2000 algo.ppo.lr_decay=false algo.ppo.log_std_init=-1.0 \
    eval.every_frames=20000 logger.log_every_frames=2000 \
    seed=0,1,2,3,4 "${COMMON[@]}" hydra.sweep.dir="$OUT/toy6_cppo_pid"
"$PY" -m coxq_torchrl.analysis "$OUT/toy6_offpolicy" "$OUT/toy6_cal" "$OUT/toy6_cppo_pid" \
    --group-by algo.name --out docs/results/toy_baselines
"$PY" -m coxq_torchrl.analysis "$OUT/toy6_offpolicy" "$OUT/toy6_cal" \
    --group-by algo.name --out docs/results/toy_baselines/off_policy
"$PY" benchmarks/results_tables.py docs/results/toy_baselines --per-run \
    > docs/results/toy_baselines/tables.md
"$PY" benchmarks/results_tables.py docs/results/toy_baselines/off_policy \
    > docs/results/toy_baselines/off_policy/tables.md
fi

# 6. The speed-limit family (docs/RESULTS.md §7), where reward and cost conflict on every step:
#    SpeedLimit1D/2D/Chain x seven algorithms x seeds 0-9, seeds outer, so that a sweep cut short
#    holds every algorithm for its first seeds. The five COX-Q-family algorithms at
#    preset=speed_limit (20,000 frames, 2000 of them random); CAL at the same preset with a
#    replay ratio of 2 (as in step 5); CPPO-PID, on-policy, at 200,000 frames (rollouts of 2000
#    over 8 envs, constant lr, initial log std -1).
SEEDS10=0,1,2,3,4,5,6,7,8,9
SPEED_LIMIT_ENVS=(SpeedLimit1D-v0 SpeedLimit2D-v0 SpeedLimitChain-v0)
if step 6; then
for ENV in "${SPEED_LIMIT_ENVS[@]}"; do
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env="$ENV" preset=speed_limit seed="$SEEDS10" algo=coxq,orac,tqc_lag,sac_lag,orac_authors \
        "${COMMON[@]}" hydra.sweep.dir="$OUT/speed_limit/$ENV/offpolicy"
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env="$ENV" preset=speed_limit seed="$SEEDS10" algo=cal optim.utd=2 \
        "${COMMON[@]}" hydra.sweep.dir="$OUT/speed_limit/$ENV/cal"
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env="$ENV" seed="$SEEDS10" algo=cppo_pid frames=200000 collector.num_envs=8 \
        collector.frames_per_batch=2000 algo.ppo.lr_decay=false algo.ppo.log_std_init=-1.0 \
        eval.every_frames=50000 eval.episodes=10 logger.log_every_frames=2000 \
        "${COMMON[@]}" hydra.sweep.dir="$OUT/speed_limit/$ENV/cppo_pid"
done
fi

# 7. Safe Velocity, SafetyHalfCheetahVelocity-v1 and SafetyHopperVelocity-v1: five algorithms x
#    seeds 0-4 at the budget of step 1 (3000 random frames, then 10,000 with one update each:
#    about 10 min per run on one core, the largest that fits the grid into a working day on two
#    cores).
if step 7; then
for ENV in SafetyHalfCheetahVelocity-v1 SafetyHopperVelocity-v1; do
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env="$ENV" seed=0,1,2,3,4 algo=coxq,orac,tqc_lag,sac_lag,orac_authors frames=13000 \
        collector.warmup_frames=3000 eval.every_frames=2500 eval.episodes=5 \
        logger.log_every_frames=1000 "${COMMON[@]}" hydra.sweep.dir="$OUT/velocity/$ENV"
done
#    COX-Q with δ held fixed at e on HalfCheetah, where no cost is paid and the default's δ
#    grows to its cap (docs/RESULTS.md §8.1): 5 runs.
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=SafetyHalfCheetahVelocity-v1 seed=0,1,2,3,4 algo=coxq algo.exploration.budget.enabled=false \
    frames=13000 collector.warmup_frames=3000 eval.every_frames=2500 eval.episodes=5 \
    logger.log_every_frames=1000 "${COMMON[@]}" \
    hydra.sweep.dir="$OUT/velocity/SafetyHalfCheetahVelocity-v1_fixed_delta"
#    COX-Q with its cap on the mean cost bound instead of the CVaR (algo.exploration.cap_bound=mean)
#    on Hopper, where the default's cap fires on 13 % of the states (docs/RESULTS.md §8.3): 5 runs.
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=SafetyHopperVelocity-v1 seed=0,1,2,3,4 algo=coxq algo.exploration.cap_bound=mean \
    frames=13000 collector.warmup_frames=3000 eval.every_frames=2500 eval.episodes=5 \
    logger.log_every_frames=1000 "${COMMON[@]}" \
    hydra.sweep.dir="$OUT/velocity/SafetyHopperVelocity-v1_cap_mean"
fi

# 8. Figures, tables and the claims table of steps 6 and 7: per task (every algorithm of the
#    task in one figure, grouped by algo.name) and aggregated across the tasks of each family.
if step 8; then
for ENV in "${SPEED_LIMIT_ENVS[@]}"; do
    [ -d "$OUT/speed_limit/$ENV" ] || continue
    "$PY" -m coxq_torchrl.analysis "$OUT/speed_limit/$ENV"/* --group-by algo.name --claims \
        --out "docs/results/speed_limit/$ENV"
done
#    IQM and stratified-bootstrap intervals over the three speed-limit tasks x seeds (rliable).
if [ -d "$OUT/speed_limit" ]; then
    "$PY" -m coxq_torchrl.analysis "$OUT/speed_limit" \
        --group-by algo.name,env.name --aggregate --out docs/results/speed_limit/aggregate
    "$PY" benchmarks/results_tables.py docs/results/speed_limit/aggregate \
        > docs/results/speed_limit/aggregate/tables.md
fi
for ENV in SafetyHalfCheetahVelocity-v1 SafetyHopperVelocity-v1; do
    [ -d "$OUT/velocity/$ENV" ] || continue
    "$PY" -m coxq_torchrl.analysis "$OUT/velocity/$ENV" --group-by algo.name --claims \
        --out "docs/results/velocity/$ENV"
done
FD="$OUT/velocity/SafetyHalfCheetahVelocity-v1_fixed_delta"
if [ -d "$FD" ]; then
    K=algo.exploration.budget.enabled
    "$PY" -m coxq_torchrl.analysis "$OUT/velocity/SafetyHalfCheetahVelocity-v1" "$FD" \
        --where algo.name=coxq --where algo.name=orac --group-by "algo.name,$K" --claims \
        --name "algo.name=coxq, $K=true=coxq" --name "algo.name=coxq, $K=false=coxq_fixed_delta" \
        --name "algo.name=orac, $K=false=orac" \
        --out docs/results/velocity/SafetyHalfCheetahVelocity-v1/fixed_delta
fi
CM="$OUT/velocity/SafetyHopperVelocity-v1_cap_mean"
if [ -d "$CM" ]; then
    K=algo.exploration.cap_bound
    "$PY" -m coxq_torchrl.analysis "$OUT/velocity/SafetyHopperVelocity-v1" "$CM" \
        --where algo.name=coxq --where algo.name=orac --group-by "algo.name,$K" --claims \
        --name "algo.name=coxq, $K=cvar=coxq" --name "algo.name=coxq, $K=mean=coxq_cap_mean" \
        --name "algo.name=orac, $K=cvar=orac" \
        --out docs/results/velocity/SafetyHopperVelocity-v1/cap_mean
fi
fi
# 9. Remedies for COX-Q's early overshoot (docs/RESULTS.md §7.4), on SpeedLimit1D-v0, seeds 0-9,
#    each against the faithful default with the same seeds: δ fixed at e (no macro-adaptation),
#    the cost critics' own learning rate (3x the preset's 1e-3), cost transitions replayed 8x as
#    often. 40 runs of 3-6 min (about 2.5 core-hours); then their claims table.
REMEDIES=("default:" "fixed_delta:algo.exploration.budget.enabled=false"
          "lr_cost_critic:optim.lr_cost_critic=3e-3" "cost_priority:replay.cost_priority=8")
if step 9; then
for R in "${REMEDIES[@]}"; do
    EXTRA=(); [ -z "${R#*:}" ] || EXTRA=("${R#*:}")
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env=SpeedLimit1D-v0 preset=speed_limit algo=coxq seed="$SEEDS10" "${EXTRA[@]}" \
        "${COMMON[@]}" hydra.sweep.dir="$OUT/remedies/SpeedLimit1D-v0/${R%%:*}"
done
K="algo.exploration.budget.enabled"
"$PY" -m coxq_torchrl.analysis "$OUT/remedies/SpeedLimit1D-v0"/* --claims --reference default \
    --name "$K=true, optim.lr_cost_critic=null, replay.cost_priority=1.0=default" \
    --name "$K=false, optim.lr_cost_critic=null, replay.cost_priority=1.0=fixed_delta" \
    --name "$K=true, optim.lr_cost_critic=0.003, replay.cost_priority=1.0=lr_cost_critic" \
    --name "$K=true, optim.lr_cost_critic=null, replay.cost_priority=8.0=cost_priority" \
    --out docs/results/speed_limit/remedies_1d
#    The remedy that helped, on SpeedLimit2D-v0 against the default, seeds 0-4 (10 runs).
for R in "default:" "cost_priority:replay.cost_priority=8"; do
    EXTRA=(); [ -z "${R#*:}" ] || EXTRA=("${R#*:}")
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env=SpeedLimit2D-v0 preset=speed_limit algo=coxq seed=0,1,2,3,4 "${EXTRA[@]}" \
        "${COMMON[@]}" hydra.sweep.dir="$OUT/remedies/SpeedLimit2D-v0/${R%%:*}"
done
"$PY" -m coxq_torchrl.analysis "$OUT/remedies/SpeedLimit2D-v0"/* --claims --reference default \
    --name "replay.cost_priority=1.0=default" --name "replay.cost_priority=8.0=cost_priority" \
    --out docs/results/speed_limit/remedies_2d
fi

# 10. SafetyHopperVelocity-v1 at 100,000 frames, the default config (10,000 random frames, then
#     one update per frame), COX-Q, ORAC, TQC-Lag and SAC-Lag on seed 0 and COX-Q on seed 1
#     (docs/RESULTS.md §8.2): where the 13k budget of step 7 stops, the speed limit starts to
#     bind. A checkpoint every 5000 frames, so a run cut off resumes
#     (checkpoint.resume=<its job dir>) with the same numbers.
if step 10; then
for RUN in coxq:0 orac:0 tqc_lag:0 sac_lag:0 coxq:1; do
    A=${RUN%:*} S=${RUN#*:}
    "$PY" train_coxq.py -m "${LAUNCH[@]}" \
        env=SafetyHopperVelocity-v1 seed="$S" algo="$A" frames=100000 eval.every_frames=5000 \
        eval.episodes=5 logger.log_every_frames=1000 progress_bar=false threads=1 \
        checkpoint.every_frames=5000 \
        hydra.sweep.dir="$OUT/velocity/SafetyHopperVelocity-v1_100k/${A}_s$S"
done
"$PY" -m coxq_torchrl.analysis "$OUT/velocity/SafetyHopperVelocity-v1_100k"/* \
    --group-by algo.name --claims --reference coxq \
    --out docs/results/velocity/SafetyHopperVelocity-v1/long_100k
fi
