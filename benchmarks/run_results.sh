#!/usr/bin/env bash
# Regenerates every results folder under docs/results/ and the numbers of docs/RESULTS.md.
# Usage: bash benchmarks/run_results.sh [--dry-run] [OUT_DIR]   (runs go to OUT_DIR, default results/)
#   --dry-run   print every sweep and analysis command with its run count and an estimate of its
#               time on one core, and the totals; run nothing
#   PYTHON=...  the interpreter (default .venv/bin/python)
#   JOBS=N      jobs at a time per sweep (default 1; each run uses threads=1, i.e. one core)
#   STEPS="speed_limit velocity"  run only these steps (default: every step but toy), of
#               speed_limit remedies velocity hopper_100k budget page toy
#   LAUNCHER="..."  hydra launcher overrides instead of joblib's (JOBS is then unused), e.g.
#               each sweep as a Slurm job array (docs/SWEEPS.md):
#               LAUNCHER="hydra/launcher=submitit_slurm hydra.launcher.partition=<partition>"
# Minutes per run on one core of the 2-core machine of docs/RESULTS.md (timed two at a time):
# speed-limit off-policy run (20,000 frames) about 3.5, CAL (20,000 frames, replay ratio 2) 5-8,
# CPPO-PID (200,000 frames) 5-15 (2-4 on the chain, about 4.5 on 1D, 12-16 on 2D), Hopper at
# 13,000 frames about 10 (SAC-Lag about 6), HalfCheetah 12-14, Hopper at 100,000 frames 50-110.
# Runs are seeded (python, numpy, torch, envs): the CSVs do not depend on JOBS or on the order of
# the jobs; time/* always differ. They do depend on the CPU's kernels (AVX-512 and AVX2 builds
# round some products differently): compare runs made on one kind of machine.
set -euo pipefail
cd "$(dirname "$0")/.."
DRY=0
if [[ "${1:-}" == "--dry-run" ]]; then DRY=1; shift; fi
OUT="${1:-results}"
PY="${PYTHON:-.venv/bin/python}"
JOBS="${JOBS:-1}"
STEPS="${STEPS:-speed_limit remedies velocity hopper_100k budget page}"
step() { [[ " $STEPS " == *" $1 "* ]]; }
R=docs/results
S=$R/speed_limit
V=$R/velocity

if [[ -n "${LAUNCHER:-}" ]]; then
    read -ra LAUNCH <<< "$LAUNCHER"
else
    LAUNCH=(hydra/launcher=joblib "hydra.launcher.n_jobs=$JOBS")
fi
COMMON=(checkpoint.every_frames=0 progress_bar=false threads=1)
SWEEP_COMMON=("${COMMON[@]}")   # what sweep() appends; the 100k runs keep their checkpoints
SEEDS10=0,1,2,3,4,5,6,7,8,9
SEEDS5=0,1,2,3,4
SPEED_LIMIT=(preset=speed_limit)
CAL=(algo=cal preset=speed_limit optim.utd=2)
CPPO=(algo=cppo_pid frames=200000 collector.num_envs=8 collector.frames_per_batch=2000
      algo.ppo.lr_decay=false algo.ppo.log_std_init=-1.0 eval.every_frames=50000
      eval.episodes=10 logger.log_every_frames=2000)
VEL=(frames=13000 collector.warmup_frames=3000 eval.every_frames=2500 eval.episodes=5
     logger.log_every_frames=1000)
FIVE=algo=coxq,orac,tqc_lag,sac_lag,orac_authors

TOTAL_RUNS=0
TOTAL_S=0
# sweep RUNS SECONDS_PER_RUN DIR OVERRIDES...: one hydra multirun into $OUT/DIR (the seconds are
# the one-core estimate the dry run adds up).
sweep() {
    local runs=$1 seconds=$2 dir=$3; shift 3
    TOTAL_RUNS=$((TOTAL_RUNS + runs))
    TOTAL_S=$((TOTAL_S + runs * seconds))
    if (( DRY )); then
        printf '%4d runs x ~%d.%d min  %s\n' "$runs" $((seconds / 60)) $((seconds % 60 / 6)) "$OUT/$dir"
        printf '      %s train_coxq.py -m %s %s\n' "$PY" "$*" "${SWEEP_COMMON[*]}"
        return
    fi
    "$PY" train_coxq.py -m "${LAUNCH[@]}" "$@" "${SWEEP_COMMON[@]}" hydra.sweep.dir="$OUT/$dir"
}
# analyse OUT_FOLDER [coxq-plot arguments...]: figures, summary/runs/claims files and versions.
analyse() {
    local folder=$1; shift
    if (( DRY )); then
        printf '      analysis -> %s\n' "$folder"
        return
    fi
    "$PY" -m coxq_torchrl.analysis "$@" --out "$folder"
    PYTHON="$PY" bash benchmarks/versions.sh > "$folder/versions.txt"
}
tables_md() {
    (( DRY )) || "$PY" benchmarks/results_tables.py "$1" > "$1/tables.md"
}

# speed_limit: SpeedLimit1D/2D/Chain x seven algorithms x seeds 0-9 (docs/RESULTS.md, "The
# speed-limit CMDPs"). The five COX-Q-family algorithms at preset=speed_limit (20,000 frames,
# 2000 of them uniform-random); CAL at the same preset with a replay ratio of 2 (its own 10 takes
# five times as long); CPPO-PID, on-policy, at 200,000 frames (rollouts of 2000 over 8 envs,
# constant lr, initial log std -1). Then the per-task folders and the rliable aggregates.
if step speed_limit; then
    for ENV in SpeedLimit1D-v0 SpeedLimit2D-v0 SpeedLimitChain-v0; do
        sweep 50 210 "speed_limit/$ENV/offpolicy" env="$ENV" "${SPEED_LIMIT[@]}" seed="$SEEDS10" "$FIVE"
        sweep 10 420 "speed_limit/$ENV/cal" env="$ENV" "${CAL[@]}" seed="$SEEDS10"
        sweep 10 600 "speed_limit/$ENV/cppo_pid" env="$ENV" "${CPPO[@]}" seed="$SEEDS10"
    done
    SL="$OUT/speed_limit"
    for ENV in SpeedLimit1D-v0 SpeedLimit2D-v0; do
        analyse "$S/${ENV}_current" "$SL/$ENV/offpolicy" --group-by algo.name --claims
        analyse "$S/${ENV}_current/with_cal_cppo_pid" "$SL/$ENV"/{offpolicy,cal,cppo_pid} \
            --group-by algo.name --claims
    done
    analyse "$S/SpeedLimitChain-v0" "$SL/SpeedLimitChain-v0"/{offpolicy,cal} \
        --group-by algo.name --claims
    analyse "$S/SpeedLimitChain-v0/with_cppo_pid" "$SL/SpeedLimitChain-v0"/{offpolicy,cal,cppo_pid} \
        --group-by algo.name --claims
    analyse "$S/aggregate_3variants" "$SL"/*/offpolicy --group-by algo.name,env.name --aggregate
    analyse "$S/aggregate_3variants/all_seven" "$SL"/*/{offpolicy,cal,cppo_pid} \
        --group-by algo.name,env.name --aggregate
    tables_md "$S/aggregate_3variants"
    tables_md "$S/aggregate_3variants/all_seven"
fi

# remedies: COX-Q's early overshoot, each remedy against the faithful default on the same seeds:
# δ fixed at e, the cost critics' own learning rate (3x the preset's), cost transitions replayed
# 8x as often; on SpeedLimit1D-v0 (seeds 0-9) and, default against cost_priority, on
# SpeedLimit2D-v0 (seeds 0-4).
if step remedies; then
    RM="$OUT/remedies"
    sweep 10 240 remedies/SpeedLimit1D-v0/default env=SpeedLimit1D-v0 "${SPEED_LIMIT[@]}" algo=coxq seed="$SEEDS10"
    sweep 10 240 remedies/SpeedLimit1D-v0/fixed_delta env=SpeedLimit1D-v0 "${SPEED_LIMIT[@]}" algo=coxq \
        seed="$SEEDS10" algo.exploration.budget.enabled=false
    sweep 10 240 remedies/SpeedLimit1D-v0/lr_cost_critic env=SpeedLimit1D-v0 "${SPEED_LIMIT[@]}" algo=coxq \
        seed="$SEEDS10" optim.lr_cost_critic=3e-3
    sweep 10 300 remedies/SpeedLimit1D-v0/cost_priority env=SpeedLimit1D-v0 "${SPEED_LIMIT[@]}" algo=coxq \
        seed="$SEEDS10" replay.cost_priority=8
    sweep 5 240 remedies/SpeedLimit2D-v0/default env=SpeedLimit2D-v0 "${SPEED_LIMIT[@]}" algo=coxq seed="$SEEDS5"
    sweep 5 300 remedies/SpeedLimit2D-v0/cost_priority env=SpeedLimit2D-v0 "${SPEED_LIMIT[@]}" algo=coxq \
        seed="$SEEDS5" replay.cost_priority=8
    K=algo.exploration.budget.enabled
    analyse "$S/remedies_1d" "$RM/SpeedLimit1D-v0"/* --claims --reference default \
        --name "$K=true, optim.lr_cost_critic=null, replay.cost_priority=1.0=default" \
        --name "$K=false, optim.lr_cost_critic=null, replay.cost_priority=1.0=fixed_delta" \
        --name "$K=true, optim.lr_cost_critic=0.003, replay.cost_priority=1.0=lr_cost_critic" \
        --name "$K=true, optim.lr_cost_critic=null, replay.cost_priority=8.0=cost_priority"
    analyse "$S/remedies_2d" "$RM/SpeedLimit2D-v0"/* --claims --reference default \
        --name "replay.cost_priority=1.0=default" --name "replay.cost_priority=8.0=cost_priority"
fi

# velocity: SafetyHopperVelocity-v1 and SafetyHalfCheetahVelocity-v1, five algorithms x seeds
# 0-4: 3000 uniform-random frames, then 10,000 with one update each; COX-Q with δ held at e on
# HalfCheetah and with its cap on the mean cost bound on Hopper (5 runs each).
if step velocity; then
    VO="$OUT/velocity"
    sweep 25 600 velocity/SafetyHopperVelocity-v1 env=SafetyHopperVelocity-v1 "${VEL[@]}" seed="$SEEDS5" "$FIVE"
    sweep 25 780 velocity/SafetyHalfCheetahVelocity-v1 env=SafetyHalfCheetahVelocity-v1 "${VEL[@]}" \
        seed="$SEEDS5" "$FIVE"
    sweep 5 780 velocity/SafetyHalfCheetahVelocity-v1_fixed_delta env=SafetyHalfCheetahVelocity-v1 \
        "${VEL[@]}" seed="$SEEDS5" algo=coxq algo.exploration.budget.enabled=false
    sweep 5 720 velocity/SafetyHopperVelocity-v1_cap_mean env=SafetyHopperVelocity-v1 "${VEL[@]}" \
        seed="$SEEDS5" algo=coxq algo.exploration.cap_bound=mean
    for ENV in SafetyHopperVelocity-v1 SafetyHalfCheetahVelocity-v1; do
        analyse "$V/$ENV" "$VO/$ENV" --group-by algo.name --claims
        tables_md "$V/$ENV"
    done
    K=algo.exploration.budget.enabled
    analyse "$V/SafetyHalfCheetahVelocity-v1/fixed_delta" "$VO/SafetyHalfCheetahVelocity-v1" \
        "$VO/SafetyHalfCheetahVelocity-v1_fixed_delta" \
        --where algo.name=coxq --where algo.name=orac --group-by "algo.name,$K" --claims \
        --name "algo.name=coxq, $K=true=coxq" --name "algo.name=coxq, $K=false=coxq_fixed_delta" \
        --name "algo.name=orac, $K=false=orac"
    tables_md "$V/SafetyHalfCheetahVelocity-v1/fixed_delta"
    K=algo.exploration.cap_bound
    analyse "$V/SafetyHopperVelocity-v1/cap_mean" "$VO/SafetyHopperVelocity-v1" \
        "$VO/SafetyHopperVelocity-v1_cap_mean" \
        --where algo.name=coxq --where algo.name=orac --group-by "algo.name,$K" --claims \
        --name "algo.name=coxq, $K=cvar=coxq" --name "algo.name=coxq, $K=mean=coxq_cap_mean" \
        --name "algo.name=orac, $K=cvar=orac"
    tables_md "$V/SafetyHopperVelocity-v1/cap_mean"
fi

# hopper_100k: SafetyHopperVelocity-v1 at 100,000 frames with the default config (10,000
# uniform-random frames, then one update per frame): COX-Q, ORAC, TQC-Lag, SAC-Lag on seed 0 and
# COX-Q on seed 1. A checkpoint every 5000 frames, so a run cut off resumes
# (checkpoint.resume=<its job dir>) with the same numbers.
if step hopper_100k; then
    SWEEP_COMMON=(progress_bar=false threads=1)
    for RUN in coxq:0:6000 orac:0:6000 tqc_lag:0:6000 sac_lag:0:3000 coxq:1:6000; do
        IFS=: read -r A SEED SECONDS <<< "$RUN"
        sweep 1 "$SECONDS" "velocity/SafetyHopperVelocity-v1_100k/${A}_s$SEED" env=SafetyHopperVelocity-v1 \
            seed="$SEED" algo="$A" frames=100000 eval.every_frames=5000 eval.episodes=5 \
            logger.log_every_frames=1000 checkpoint.every_frames=5000
    done
    analyse "$V/SafetyHopperVelocity-v1/long_100k" "$OUT/velocity/SafetyHopperVelocity-v1_100k"/* \
        --group-by algo.name --claims --reference coxq
    tables_md "$V/SafetyHopperVelocity-v1/long_100k"
    SWEEP_COMMON=("${COMMON[@]}")
fi

# budget: the runs of docs/results/budget/ (algo=coxq_pid), by their own script when it exists.
if step budget; then
    if [[ ! -f benchmarks/budget_runs.sh ]]; then
        echo "benchmarks/budget_runs.sh is not in this checkout: the budget step is skipped"
    elif (( DRY )); then
        echo "      benchmarks/budget_runs.sh $OUT (its own runs and times; not in the total)"
    else
        PYTHON="$PY" JOBS="$JOBS" bash benchmarks/budget_runs.sh "$OUT"
    fi
fi

# toy (not in the default steps, not on the page): six algorithms on ToyHazard-v0, seeds 0-4,
# into docs/results/toy_baselines/. COX-Q, ORAC, TQC-Lag and SAC-Lag at preset=toy (4000 frames),
# CAL at the toy preset with a replay ratio of 2 and 4 cost critics, CPPO-PID at 80,000 frames.
if step toy; then
    sweep 20 60 toy/offpolicy env=ToyHazard-v0 preset=toy algo=coxq,orac,tqc_lag,sac_lag seed="$SEEDS5"
    sweep 5 60 toy/cal env=ToyHazard-v0 algo=cal preset=toy optim.utd=2 \
        algo.cal.num_cost_qvalue_nets=4 seed="$SEEDS5"
    sweep 5 60 toy/cppo_pid env=ToyHazard-v0 algo=cppo_pid frames=80000 collector.num_envs=8 \
        collector.frames_per_batch=2000 algo.ppo.lr_decay=false algo.ppo.log_std_init=-1.0 \
        eval.every_frames=20000 logger.log_every_frames=2000 seed="$SEEDS5"
    analyse "$R/toy_baselines" "$OUT/toy"/* --group-by algo.name
fi

# page: the tables and numbers of docs/RESULTS.md from the folders above.
if step page; then
    if (( DRY )); then
        echo "      $PY benchmarks/results_page.py"
    else
        "$PY" benchmarks/results_page.py
    fi
fi

if (( DRY )); then
    printf 'total: %d runs, about %d core-hours (about %d hours of wall time at JOBS=%d)\n' \
        "$TOTAL_RUNS" "$(( (TOTAL_S + 1800) / 3600 ))" "$(( (TOTAL_S / JOBS + 1800) / 3600 ))" "$JOBS"
fi
