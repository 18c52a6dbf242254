#!/usr/bin/env bash
# Regenerates every number and figure of docs/RESULTS.md (see that page for the budgets).
# Usage: bash benchmarks/run_results.sh [OUT_DIR]   (default: results/)
#   PYTHON=...  the interpreter (default .venv/bin/python)
#   JOBS=N      jobs at a time (default 1; each uses threads=1, i.e. one core)
#   SKIP_COMPUTE=1  skip step 4 (the throughput benchmark; run it on an otherwise idle machine)
#   LAUNCHER="..."  hydra launcher overrides instead of joblib's (JOBS is then unused), e.g.
#                   each sweep as a Slurm job array (docs/SWEEPS.md):
#                   LAUNCHER="hydra/launcher=submitit_slurm hydra.launcher.partition=<partition>
#                   hydra.launcher.timeout_min=120"
# With JOBS=1 this takes about 3.5 h on one core: Hopper 12 runs x 10-15 min, toy 40 runs x
# 20-40 s, and step 5's six-algorithm toy comparison (20 runs x 25-95 s, CAL and CPPO-PID 10
# runs x 30-60 s, docs/RESULTS.md §6).
# Runs are seeded (python, numpy, torch, envs): the CSVs should not depend on JOBS or on the
# order of the jobs (checked on toy seed 0 and Hopper, docs/RESULTS.md §5); time/* always differ.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-results}"
PY="${PYTHON:-.venv/bin/python}"
JOBS="${JOBS:-1}"
mkdir -p "$OUT"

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
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    seed=0,1,2,3 algo=coxq,orac,tqc_lag frames=13000 collector.warmup_frames=3000 \
    eval.every_frames=2500 eval.episodes=5 logger.log_every_frames=1000 "${COMMON[@]}" \
    hydra.sweep.dir="$OUT/hopper_ablation"

# 2. The toy CMDP: four variants x ten seeds with the toy preset (4000 frames each).
"$PY" train_coxq.py -m "${LAUNCH[@]}" \
    env=ToyHazard-v0 preset=toy algo=coxq,orac,tqc_lag,sac_lag seed=0,1,2,3,4,5,6,7,8,9 \
    "${COMMON[@]}" hydra.sweep.dir="$OUT/toy"

# 3. Figures, summary.csv (per algo: mean, std, 95 % t-interval) and runs.csv (per seed).
#    Default grouping: runs whose configs differ only in the seed form one group (one per algo).
"$PY" -m coxq_torchrl.analysis "$OUT/hopper_ablation" --out docs/results/hopper_ablation
"$PY" -m coxq_torchrl.analysis "$OUT/toy" --out docs/results/toy
#    The page's tables, from those summary.csv / runs.csv files.
"$PY" benchmarks/results_tables.py docs/results/hopper_ablation --per-run \
    > docs/results/hopper_ablation/tables.md
"$PY" benchmarks/results_tables.py docs/results/toy --per-run > docs/results/toy/tables.md

# 4. Compute: training frames/s of the default config (eager, compiled; 1 and 2 threads) and
#    TorchRL's plain TQC loop on the same task, in one command.
if [ -z "${SKIP_COMPUTE:-}" ]; then
    "$PY" benchmarks/bench_train_fps.py --frames 300 --torchrl-tqc | tee docs/results/compute.txt
fi

# 5. Six algorithms on the toy CMDP, seeds 0-4 (docs/RESULTS.md §6). The four COX-Q-family
#    algos with the toy preset (4000 frames); CAL and CPPO-PID with the settings of
#    tests/test_learning_baselines.py: CAL at the toy preset with a replay ratio of 2 (its own 10
#    takes five times as long) and the authors' 4 cost critics; CPPO-PID, on-policy, at 80,000
#    frames (rollouts of 2000 over 8 envs, constant lr, initial log std -1).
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
