#!/usr/bin/env bash
# The device check of the array engine (issue 24), for a machine with an NVIDIA GPU.
# Not run yet (no GPU was lent to the session that wrote it).  One script, a few minutes:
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
echo "== GPU: array engine (path.device = gpu) against LAMMPS multi-image, 1 rank"
timeout 420 "$PY" analysis/bench_engines.py --device gpu --n 2500 10000 40000 160000 --images 16 32 --repeat 5
echo "== GPU, K = 64 (array engine only)"
timeout 120 "$PY" analysis/bench_engines.py --device gpu --engines array --n 40000 160000 --images 64 --repeat 5
echo "== CPU reference rows (array engine on the host CPU)"
timeout 120 "$PY" analysis/bench_engines.py --device cpu --n 10000 40000 --images 32 --repeat 2
