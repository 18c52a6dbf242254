#!/usr/bin/env bash
# GPU check, in under 8 minutes on one H100 (each step has its own timeout):
#   1. the update benchmark: eager, compiled, CUDA graphs and bf16 (bench_loss_update.py);
#   2. the exploration benchmark on the GPU, eager and replayed as a CUDA graph;
#   3. a 20k-frame SafetyHopperVelocity-v1 training run with 64 envs (device=cuda,
#      optim.cudagraphs=true, UTD 1), printing frames/s and updates/s.
# --dry-run builds and runs the same three steps on the CPU at a tiny size (the test suite
# runs it); it needs no GPU.
#
# Usage: bash benchmarks/gpu_check.sh [--dry-run]
#   env PYTHON (default .venv/bin/python, else python3), REPEATS (update benchmark, default 20)
set -uo pipefail
cd "$(dirname "$0")/.."

DRY=0
case "${1:-}" in
  --dry-run) DRY=1 ;;
  "") ;;
  *) echo "usage: bash benchmarks/gpu_check.sh [--dry-run] (got '$1')" >&2; exit 2 ;;
esac
if [[ -n "${PYTHON:-}" ]]; then PY="$PYTHON"
elif [[ -x .venv/bin/python ]]; then PY=.venv/bin/python
else PY=python3; fi
REPEATS="${REPEATS:-20}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"

if (( DRY )); then
  DEVICE=cpu
  T_UPDATE=180; T_EXPLORE=120; T_TRAIN=240
else
  DEVICE=cuda
  # 120 + 70 + 200 s (+20 s grace each to stop): the whole check stays under 8 minutes even
  # if every step times out.
  T_UPDATE=120; T_EXPLORE=70; T_TRAIN=200
  if ! "$PY" -c 'import sys, torch; sys.exit(not torch.cuda.is_available())'; then
    echo "gpu_check: CUDA is not available to $PY (use --dry-run for the CPU check)" >&2
    exit 2
  fi
  nvidia-smi -L 2>/dev/null || true
fi
echo "gpu_check: device=$DEVICE dry_run=$DRY python=$PY commit=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"

FAILED=()
run_step() {  # name, timeout (s), command...
  local name="$1" limit="$2"; shift 2
  echo
  echo "=== $name (timeout ${limit}s): $*"
  local start=$SECONDS
  # SIGTERM first: the training benchmark then prints the part of its run that finished.
  timeout -k 20 "$limit" "$@"
  local rc=$?
  echo "=== $name: exit $rc after $((SECONDS - start)) s"
  if (( rc == 124 )); then echo "=== $name: TIMED OUT"; fi
  if (( rc != 0 )); then FAILED+=("$name"); fi
}

# 1. Update benchmark (its --device/--modes/--repeats interface).
if "$PY" benchmarks/bench_loss_update.py --help 2>/dev/null | grep -q -- "--modes"; then
  if (( DRY )); then
    run_step "update benchmark" "$T_UPDATE" "$PY" benchmarks/bench_loss_update.py \
      --device cpu --modes eager --repeats 1
  else
    run_step "update benchmark" "$T_UPDATE" "$PY" benchmarks/bench_loss_update.py \
      --device cuda --modes eager,compiled,cudagraphs,bf16 --repeats "$REPEATS"
  fi
else
  echo
  echo "=== update benchmark: SKIPPED: benchmarks/bench_loss_update.py on this checkout has no"
  echo "    --device/--modes/--repeats interface (it prints no 'updates/s' for this check)"
fi

# 2. Exploration benchmark.
if (( DRY )); then
  run_step "exploration benchmark" "$T_EXPLORE" "$PY" benchmarks/bench_exploration.py \
    --device cpu --batch 1 --iters 5 --rounds 1
else
  run_step "exploration benchmark" "$T_EXPLORE" "$PY" benchmarks/bench_exploration.py \
    --device cuda --cudagraphs
fi

# 3. Training run: 64 envs, one step of each per batch, UTD 1, 20k frames in all.
GRAPHS=()
if grep -q "cudagraphs:" coxq_torchrl/configs/config.yaml; then
  (( DRY )) || GRAPHS=(--cudagraphs)
else
  echo
  echo "=== note: optim.cudagraphs is not in this checkout's config: training runs without it"
fi
if (( DRY )); then
  run_step "training run" "$T_TRAIN" "$PY" benchmarks/bench_num_envs.py --device cpu \
    --num-envs 4 --utd 1 --warmup 256 --frames 16 "algo.hidden=[16,16]" "optim.batch_size=32"
else
  run_step "training run" "$T_TRAIN" "$PY" benchmarks/bench_num_envs.py --device cuda \
    --num-envs 64 --utd 1 --warmup 5120 --frames 14880 "${GRAPHS[@]}"
fi

echo
if (( ${#FAILED[@]} )); then
  echo "gpu_check: FAILED: ${FAILED[*]} (after $SECONDS s)"
  exit 1
fi
echo "gpu_check: all steps passed in $SECONDS s"
