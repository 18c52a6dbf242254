#!/usr/bin/env bash
# Regenerates docs/results/budget/: COX-Q with the budget guard (algo=coxq_guard) on the
# speed-limit family (3 variants x seeds 0-9) and on SafetyHopperVelocity-v1 (seeds 0-4, the Safe
# Velocity setting of docs/RESULTS.md); the ablations: COX-Q with the episode shield
# (algo=coxq_shield) on the same grid and Hopper seeds, the guard's ledger with only the warm-up
# left out of its rate (five probe seeds), COX-Q with the realised-cost floor
# (algo=coxq_pid) on the same grid, the floor's own variants on SpeedLimit1D-v0, and the shield
# at rho = 1, alone and with the floor, and at rho = 0.5 with the floor, on four probe seeds, and
# at rho = 2 alone on four 1D seeds, and with twice the Q-scale limit d on 1D seeds 0-3; COX-Q
# with the budget ledger's shield (algo=coxq_ledger) on the speed-limit grid, with a
# 400-transition window on the grid too, at rho = 1.2 on three seeds and with the uniform
# fallback on two (and toy seeds 7 and 8), and the episode shield
# with the cost critics' fallback (fallback=min_cost, rho = 1) on 1D seeds 0-9;
# COX-Q, coxq_pid, coxq_shield, coxq_ledger (windows 1000 and 400), coxq_guard and the min_cost shield on the
# toy CMDP (seeds 0-9);
# then every_run.csv, claims.md and
# the per-run series with benchmarks/budget_table.py. The rows of the paper's COX-Q, TQC-Lag,
# ORAC and SAC-Lag come from their committed per-run summaries (docs/results/speed_limit/*,
# docs/results/velocity/SafetyHopperVelocity-v1).
#
# Usage: bash benchmarks/budget_runs.sh [OUT_DIR] [--dry-run]   (default OUT_DIR: results/budget)
#   PYTHON=...  the interpreter (default .venv/bin/python)
#   JOBS=N      jobs at a time (default 1; each uses threads=1, i.e. one core)
# Speed-limit runs take 3-4 min, Hopper runs about 10 min and toy runs under a minute, each on
# one core (--dry-run prints the total).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=results/budget
DRY=0
for arg in "$@"; do
    case "$arg" in
        --dry-run) DRY=1 ;;
        *) OUT="$arg" ;;
    esac
done
PY="${PYTHON:-.venv/bin/python}"
JOBS="${JOBS:-1}"
LAUNCH=(hydra/launcher=joblib "hydra.launcher.n_jobs=$JOBS")
COMMON=(checkpoint.every_frames=0 progress_bar=false threads=1)
SEEDS=0,1,2,3,4,5,6,7,8,9
HOPPER=(env=SafetyHopperVelocity-v1 frames=13000 collector.warmup_frames=3000
        eval.every_frames=2500 eval.episodes=5 logger.log_every_frames=1000)
TOTAL_MIN=0

run() {  # run MINUTES_PER_RUN N_RUNS train_coxq.py-arguments...
    local minutes=$1 n=$2
    shift 2
    TOTAL_MIN=$((TOTAL_MIN + minutes * n))
    if [[ $DRY == 1 ]]; then
        echo "$n runs x ~$minutes min: $PY train_coxq.py -m ${LAUNCH[*]} $* ${COMMON[*]}"
    else
        "$PY" train_coxq.py -m "${LAUNCH[@]}" "$@" "${COMMON[@]}"
    fi
}

for algo in coxq_guard coxq_shield coxq_pid; do
    for task in SpeedLimit1D-v0 SpeedLimit2D-v0 SpeedLimitChain-v0; do
        run 4 10 env=$task preset=speed_limit algo=$algo seed=$SEEDS \
            hydra.sweep.dir="$OUT/${algo}_$task"
    done
    run 10 5 "${HOPPER[@]}" algo=$algo seed=0,1,2,3,4 hydra.sweep.dir="$OUT/${algo}_hopper"
done

# The floor's ablations on SpeedLimit1D-v0, seeds 0-2 (the slow release: seeds 2 and 3, COX-Q's
# two largest overruns among seeds 0-3): no integral term; the floor on TQC-Lag (no
# exploration shift); the floor with a slow release (tau = 4000 transitions).
ABL=(env=SpeedLimit1D-v0 preset=speed_limit seed=0,1,2)
run 4 3 "${ABL[@]}" algo=coxq_pid algo.cost_floor.ki=0 hydra.sweep.dir="$OUT/ablation_ki0"
run 4 3 "${ABL[@]}" algo=tqc_lag algo.cost_floor.enabled=true \
    hydra.sweep.dir="$OUT/ablation_tqc_lag_floor"
run 4 2 env=SpeedLimit1D-v0 preset=speed_limit seed=2,3 algo=coxq_pid algo.cost_floor.release=4000 \
    hydra.sweep.dir="$OUT/ablation_release4000"

# The shield's probes: 1D seeds 4 and 5, 2D seed 0 and chain seed 2 (the floor's largest
# peaks and its lowest return): rho = 1 alone, rho = 1 and rho = 0.5 with the floor.
PROBES=("SpeedLimit1D-v0 4,5" "SpeedLimit2D-v0 0" "SpeedLimitChain-v0 2")
for probe in "${PROBES[@]}"; do
    read -r task seeds <<< "$probe"
    P=(env=$task preset=speed_limit seed=$seeds)
    n=$(( $(tr -cd , <<< "$seeds" | wc -c) + 1 ))
    run 4 $n "${P[@]}" algo=coxq_shield algo.shield.threshold=1 \
        hydra.sweep.dir="$OUT/ablation_shield1_$task"
    run 4 $n "${P[@]}" algo=coxq_pid algo.shield.enabled=true algo.shield.threshold=1 \
        hydra.sweep.dir="$OUT/ablation_pid_shield1_$task"
    run 4 $n "${P[@]}" algo=coxq_pid algo.shield.enabled=true algo.shield.threshold=0.5 \
        hydra.sweep.dir="$OUT/ablation_pid_shield05_$task"
done

# The shield's allowance: rho = 2 on 1D seeds 0, 1, 4 and 5 (is the 1D return lost to the cap?).
run 4 4 env=SpeedLimit1D-v0 preset=speed_limit seed=0,1,4,5 algo=coxq_shield \
    algo.shield.threshold=2 hydra.sweep.dir="$OUT/ablation_shield2_SpeedLimit1D-v0"
# The shield with d doubled (is the 1D policy held back by the cost penalty?).
run 4 4 env=SpeedLimit1D-v0 preset=speed_limit seed=0,1,2,3 algo=coxq_shield \
    algo.q_cost_limit=5.0 hydra.sweep.dir="$OUT/ablation_shield_d5_SpeedLimit1D-v0"

# The budget ledger's shield on the speed-limit grid, and the cost critics' fallback with the
# episode trigger on 1D. (The probes of docs/results/budget/ablations and toy labelled with
# tolerance=, strict_threshold=, episode_threshold= or resolution= used options that were
# removed after them: commit d306063 has them; trigger=pace is at commit efaaf82 and
# coxq_shield+policy_only_replay at b39d8f1; versions.txt says which runs.)
for task in SpeedLimit1D-v0 SpeedLimit2D-v0 SpeedLimitChain-v0; do
    run 4 10 env=$task preset=speed_limit algo=coxq_ledger seed=$SEEDS \
        hydra.sweep.dir="$OUT/ablation_ledger_$task"
    run 4 10 env=$task preset=speed_limit algo=coxq_ledger algo.shield.window=400 seed=$SEEDS \
        hydra.sweep.dir="$OUT/ablation_ledger_w400_$task"
done
run 4 1 env=SpeedLimit1D-v0 preset=speed_limit algo=coxq_ledger algo.shield.threshold=1.2 seed=0 \
    hydra.sweep.dir="$OUT/ablation_ledger_rho1.2_SpeedLimit1D-v0"
run 4 2 env=SpeedLimit2D-v0 preset=speed_limit algo=coxq_ledger algo.shield.threshold=1.2 seed=5,9 \
    hydra.sweep.dir="$OUT/ablation_ledger_rho1.2_SpeedLimit2D-v0"
run 4 2 env=SpeedLimit1D-v0 preset=speed_limit algo=coxq_ledger algo.shield.fallback=uniform \
    seed=0,1 hydra.sweep.dir="$OUT/ablation_ledger_uniform_SpeedLimit1D-v0"
run 10 5 "${HOPPER[@]}" algo=coxq_ledger seed=0,1,2,3,4 hydra.sweep.dir="$OUT/ablation_ledger_hopper"
# The guard's first part alone: the ledger with the warm-up out of its rate, no per-episode cap,
# on the seeds of coxq_ledger's largest peaks (1D 0 and 3, 2D 5 and 9, chain 2).
for probe in "SpeedLimit1D-v0 0,3" "SpeedLimit2D-v0 5,9" "SpeedLimitChain-v0 2"; do
    read -r task seeds <<< "$probe"
    run 4 2 env=$task preset=speed_limit algo=coxq_ledger algo.shield.rate_after_warmup=true \
        seed=$seeds hydra.sweep.dir="$OUT/ablation_ledger_rate_$task"
done
run 4 10 env=SpeedLimit1D-v0 preset=speed_limit seed=$SEEDS algo=coxq_shield \
    algo.shield.threshold=1 algo.shield.fallback=min_cost \
    hydra.sweep.dir="$OUT/ablation_min_cost_SpeedLimit1D-v0"

# The toy CMDP, seeds 0-9 (tests/test_learning_budget.py's setting).
run 1 50 env=ToyHazard-v0 preset=toy algo=coxq,coxq_pid,coxq_shield,coxq_ledger,coxq_guard \
    seed=$SEEDS \
    hydra.sweep.dir="$OUT/toy"
run 1 10 env=ToyHazard-v0 preset=toy algo=coxq_shield algo.shield.threshold=1 \
    algo.shield.fallback=min_cost seed=$SEEDS hydra.sweep.dir="$OUT/toy_min_cost"
run 1 10 env=ToyHazard-v0 preset=toy algo=coxq_ledger algo.shield.window=400 seed=$SEEDS \
    hydra.sweep.dir="$OUT/toy_ledger_w400"
run 1 2 env=ToyHazard-v0 preset=toy algo=coxq_ledger algo.shield.fallback=uniform seed=7,8 \
    hydra.sweep.dir="$OUT/toy_ledger_uniform"

S=docs/results/speed_limit
TABLE=(benchmarks/budget_table.py
       --summaries "SpeedLimit1D-v0:5:$S/SpeedLimit1D-v0_current"
                   "SpeedLimit2D-v0:5:$S/SpeedLimit2D-v0_current"
                   "SpeedLimitChain-v0:5:$S/SpeedLimitChain-v0"
                   "SafetyHopperVelocity-v1:25:docs/results/velocity/SafetyHopperVelocity-v1")
if [[ $DRY == 1 ]]; then
    echo "then: $PY ${TABLE[*]} --runs $OUT/coxq_guard_* --out docs/results/budget"
    echo "and the ablation and toy tables into docs/results/budget/{ablations,toy}"
    echo "total: about $((TOTAL_MIN / 60)) h $((TOTAL_MIN % 60)) min on one core (JOBS=1)"
    exit 0
fi
"$PY" "${TABLE[@]}" --runs "$OUT"/coxq_guard_* --out docs/results/budget
"$PY" "${TABLE[@]}" --runs "$OUT"/ablation_* "$OUT"/coxq_pid_* "$OUT"/coxq_shield_* \
    "$OUT"/coxq_guard_* --new coxq_shield \
    --algos "coxq_shield,coxq_guard,coxq_ledger(rate_after_warmup=true),coxq,tqc_lag,coxq_pid,coxq_pid(ki=0),coxq_pid(release=4000),\
tqc_lag+floor,coxq_shield(threshold=1),coxq_shield(threshold=2),\
coxq_pid+shield(threshold=1),coxq_pid+shield(threshold=0.5),coxq_ledger,\
coxq_shield(threshold=1,fallback=min_cost),coxq_shield(q_cost_limit=5),\
coxq_ledger(window=400),coxq_ledger(threshold=1.2),coxq_ledger(fallback=uniform)" \
    --out docs/results/budget/ablations
"$PY" benchmarks/budget_table.py --runs "$OUT/toy" "$OUT/toy_min_cost" "$OUT/toy_ledger_w400" \
    "$OUT/toy_ledger_uniform" --new coxq_shield --algos all \
    --out docs/results/budget/toy
PYTHON="$PY" bash benchmarks/versions.sh > docs/results/budget/versions.txt
