#!/usr/bin/env bash
# Prints the version info behind a results folder: commit, interpreter, libraries, CPU.
# Usage: PYTHON=.venv/bin/python bash benchmarks/versions.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
echo "commit $(git rev-parse HEAD 2>/dev/null || echo unknown)"
"$PY" -c 'import platform, sys, torch, torchrl, tensordict, gymnasium, mujoco, hydra
print("python", sys.version.split()[0], "|", platform.platform())
print("torch", torch.__version__, "| torchrl", torchrl.__version__, "| tensordict",
      tensordict.__version__, "| gymnasium", gymnasium.__version__, "| mujoco",
      mujoco.__version__, "| hydra", hydra.__version__)'
echo "cpu: $(nproc) logical core(s), $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
# The SIMD extensions decide how the CPU kernels round (an AVX-512 and an AVX2 build of the same
# run differ in the last bits, and the runs then diverge), so they belong to a run's record.
echo "cpu flags: $(grep -m1 '^flags' /proc/cpuinfo | tr ' ' '\n' | grep -E '^(avx|fma|amx)' | xargs)"
"$PY" -c 'import torch; print("torch cpu capability", torch.backends.cpu.get_cpu_capability())'
