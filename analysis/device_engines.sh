#!/usr/bin/env bash
# The device check of the array engine (issue 24), for a machine with an NVIDIA GPU.
# Not run yet (no GPU was lent to the session that wrote it).  One script, at most 9 minutes
# (each part under its own timeout; a failed part is reported and the rest still runs):
#   bash analysis/device_engines.sh [PYTHON]      (default: .venv/bin/python)
# Needs, in that Python: the installed project (make install), and JAX with CUDA
# ("jax[cuda12]" in place of "jax[cpu]"; the device machine has no network, so bring a
# prepared environment).  Prints: the GPU, JAX's devices, then the benchmark table of
# analysis/bench_engines.py (LAMMPS multi-image on one CPU core against the array engine
# on the GPU, the same states; the last column is the largest F^C difference relative to
# LAMMPS's, which must stay at round-off, ~1e-15), and the same on the CPU for reference.
# Goal of the issue: at N = 40,000 and K = 32, >= 20x the LAMMPS engine on one core.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true
"$PY" - <<'PYEOF'
import jax
jax.config.update("jax_enable_x64", True)
print("jax", jax.__version__, "devices:", jax.devices())
PYEOF
export OMP_NUM_THREADS=1
fail=0
run() { "$@" || { echo "(failed or timed out: $*)"; fail=1; }; }
echo "== equality with LAMMPS (1e-12) and run-to-run bits on the GPU, then with deterministic scatters"
run timeout 90 "$PY" analysis/device_check_array.py --device gpu
XLA_FLAGS=--xla_gpu_deterministic_ops=true run timeout 90 "$PY" analysis/device_check_array.py --device gpu
echo "== GPU: array engine (path.device = gpu) against LAMMPS multi-image, 1 rank"
run timeout 240 "$PY" analysis/bench_engines.py --device gpu --n 2500 10000 40000 --images 16 32 --repeat 5
echo "== GPU, larger (array engine only)"
run timeout 60 "$PY" analysis/bench_engines.py --device gpu --engines array --n 160000 --images 16 32 64 --repeat 3
echo "== CPU reference rows (array engine on the host CPU)"
run timeout 60 "$PY" analysis/bench_engines.py --device cpu --n 10000 40000 --images 32 --repeat 2
exit $fail
