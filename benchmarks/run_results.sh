#!/usr/bin/env bash
# Regenerates every number and figure of docs/RESULTS.md (see that page for the budgets).
# Usage: bash benchmarks/run_results.sh [OUT_DIR]   (default: results/)
# Runs two jobs at a time (joblib launcher, threads=1 each): about 35 min on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-results}"
PY="${PYTHON:-.venv/bin/python}"

# 1. Ablation on Safe Velocity at a reduced budget: 3000 random + 10000 training frames.
"$PY" train_coxq.py -m hydra/launcher=joblib hydra.launcher.n_jobs=2 \
    algo=coxq,orac,tqc_lag seed=0 frames=13000 collector.warmup_frames=3000 \
    eval.every_frames=2500 eval.episodes=5 logger.log_every_frames=1000 \
    checkpoint.every_frames=0 progress_bar=false hydra.sweep.dir="$OUT/hopper_ablation"

# 2. The toy CMDP: four variants x five seeds with the toy preset.
"$PY" train_coxq.py -m hydra/launcher=joblib hydra.launcher.n_jobs=2 \
    env=ToyHazard-v0 preset=toy algo=coxq,orac,tqc_lag,sac_lag seed=0,1,2,3,4 \
    checkpoint.every_frames=0 progress_bar=false hydra.sweep.dir="$OUT/toy"

# 3. Figures and summaries.
"$PY" -m coxq_torchrl.plot "$OUT/hopper_ablation" --out docs/results/hopper_ablation
"$PY" -m coxq_torchrl.plot "$OUT/toy" --out docs/results/toy

# 4. Compute: training frames/s of the default config (eager, compiled; 1 and 2 threads) and
#    TorchRL's plain TQC loop on the same task, in one command.
"$PY" benchmarks/bench_train_fps.py --frames 300 --torchrl-tqc | tee docs/results/compute.txt
