#!/usr/bin/env python
"""Benchmark of the image engines at fixed positions: the LAMMPS multi-image engine
(pair sph/korteweg ``images K``, one rank, one thread) against the array engine (JAX,
pyworkflow.arrays) on the CPU, or a GPU where JAX sees one.

Not a test: it prints a table.  Set-up: the main job's physics (droplet-2d-small:
spacing 0.5, sigma 0.6, cutoff 3 sigma, tapered kernel, friction eta = 3, the scene's
automatic penalty) on a square periodic lattice of N particles (box side 0.5 sqrt(N));
K images of random masses and momenta around a droplet.  Each (engine, N, K) runs in
its own process (``--one``); its peak memory is the peak RSS during the timed calls
above the RSS before them (after the set-up and the first call, which compiles; Linux
/proc/self/clear_refs resets the peak), i.e. what the evaluations add.  What is timed: ``evaluate_images(M, P,
want_mu=True)`` (every image's F^C, -R v, mu, F_h), the best of ``--repeat`` calls after
one warm-up call (the array engine's first call compiles: printed separately).

Columns: µs per particle-image (wall time / (N K)); the first call's seconds (the array
engine compiles there); "peak MB", "B/(N K)": what the timed calls add to the memory
(MB, bytes per particle-image; buffers the first call left for reuse are not counted);
"total MB": the process's peak above its RSS after the imports (set-up, LAMMPS instance,
XLA's compilation); the largest relative difference between the engines' F^C (same
state; checks the run).

Usage: .venv/bin/python analysis/bench_engines.py [--n 2500 10000] [--images 16]
       [--repeat 3] [--device cpu|gpu|auto] [--xla-threads T] [--engines lammps,array]
Default: N = 2,500 and 10,000, K = 16 (about a minute on this 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _status_mb(key):
    """VmRSS or VmHWM of this process (MB), from /proc/self/status."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reset_peak():
    """Reset the peak RSS (VmHWM) to the current RSS (Linux: clear_refs 5); False if not."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def one(engine: str, n: int, K: int, repeat: int, device: str, dump: str | None):
    """Time one engine on one size in this process; print one JSON line."""
    sys.path.insert(0, ROOT)
    import numpy as np

    from pyworkflow.config import scene as S
    from pyworkflow.lammps.engine import MultiImageEngine, pair_settings
    from pyworkflow.physics.lattice import square_lattice

    sc = S.load(os.path.join(ROOT, "inputs", "scenes", "droplet-2d-small.toml"))
    side = 0.5 * round(n ** 0.5)
    box = (side, side)
    x = square_lattice(box, 0.5)
    n = len(x)
    pair = pair_settings(sc)
    rng = np.random.default_rng(1)
    r = np.linalg.norm(x - 0.5 * np.asarray(box), axis=1)
    rho = 1.2 + 0.8 * (1 - np.tanh(r - 0.25 * side))
    M = (rho * 0.25)[None] * rng.uniform(0.9, 1.1, (K, n))
    P = 0.2 * M[:, :, None] * rng.standard_normal((K, n, 2))
    if engine == "array":
        import jax  # noqa: F401  (in the baseline: imports are not the engine's memory)
    rss0 = _status_mb("VmRSS")
    if engine == "array":
        import jax  # noqa: F401  (imported before the baseline memory)

        from pyworkflow.arrays.engine import ArrayEngine

        eng = ArrayEngine(box, x, pair, device=device, notice=lambda s: print(s, file=sys.stderr))
        where = eng.device.platform
    else:
        eng = MultiImageEngine(box, x, pair, images=K)
        where = "cpu (LAMMPS, 1 rank)"
    t = time.perf_counter()
    fr = eng.evaluate_images(M, P, want_mu=True)  # the array engine compiles here
    first = time.perf_counter() - t
    del fr
    hwm_setup = _status_mb("VmHWM")  # set-up and first call (XLA's compilation included)
    _reset_peak()
    base = _status_mb("VmRSS")
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fr = eng.evaluate_images(M, P, want_mu=True)
        best = min(best, time.perf_counter() - t)
    peak = _status_mb("VmHWM") - base
    total = max(_status_mb("VmHWM"), hwm_setup) - rss0
    if dump:
        np.save(dump, np.asarray(fr.fc))
    eng.close()
    print(json.dumps(dict(engine=engine, where=where, n=n, K=K, us=best / (n * K) * 1e6,
                          first=first, peak_mb=peak, bytes_per=peak * 2**20 / (n * K),
                          total_mb=total)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2500, 10000])
    ap.add_argument("--images", type=int, nargs="+", default=[16])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--engines", default="lammps,array")
    ap.add_argument("--xla-threads", type=int, default=0,
                    help="1: XLA on one thread (the LAMMPS engine's one core); 0: XLA's default")
    ap.add_argument("--one", nargs=2, metavar=("ENGINE", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--dump", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        one(a.one[0], int(a.one[1]), a.images[0], a.repeat, a.device, a.dump)
        return 0
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if a.xla_threads == 1:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false "
                            "intra_op_parallelism_threads=1").strip()
    import tempfile

    import numpy as np

    print(f"{'engine':8s} {'where':22s} {'N':>7s} {'K':>3s} {'us/(N K)':>9s} {'first s':>8s} "
          f"{'peak MB':>8s} {'B/(N K)':>8s} {'total MB':>8s} {'max|dF^C|/max|F^C|':>19s}")
    tmp = tempfile.mkdtemp(prefix="bench-engines-")
    for n in a.n:
        for K in a.images:
            ref = None
            for engine in a.engines.split(","):
                dump = os.path.join(tmp, f"{engine}-{n}-{K}.npy")
                cmd = [sys.executable, os.path.abspath(__file__), "--one", engine, str(n),
                       "--images", str(K), "--repeat", str(a.repeat), "--device", a.device,
                       "--dump", dump]
                out = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if out.returncode != 0:
                    print(out.stderr[-2000:], file=sys.stderr)
                    return 1
                r = json.loads(out.stdout.strip().splitlines()[-1])
                fc = np.load(dump)
                diff = ""
                if ref is None:
                    ref = fc
                else:
                    diff = f"{np.abs(fc - ref).max() / np.abs(ref).max():.1e}"
                print(f"{r['engine']:8s} {r['where']:22s} {r['n']:7d} {r['K']:3d} {r['us']:9.3f} "
                      f"{r['first']:8.2f} {r['peak_mb']:8.1f} {r['bytes_per']:8.0f} {r['total_mb']:8.1f} "
                      f"{diff:>19s}",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
