#!/usr/bin/env python
"""The density sum rho_i = m_i W(0) + sum over the half pair list, K = 16 images: JAX
`segment_sum` (jit, float64, CPU) against numpy `np.bincount` (the library choice of the
array engine, issue 24).  Usage: .venv/bin/python analysis/bench_density_sum.py [N]
(default 10,000; prints the agreement and ms per call, best of 5)."""
import os
import sys, time
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import numpy as np
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from pyworkflow.arrays.pairs import from_kdtree
from pyworkflow.physics.lattice import square_lattice
from pyworkflow.physics.kernel import Kernel
N = int(sys.argv[1]) if len(sys.argv) > 1 else 10000
K = 16
side = 0.5 * round(N ** 0.5); box = (side, side)
x = square_lattice(box, 0.5); n = len(x)
pg = from_kdtree(box, x, 1.8)
o = np.argsort(pg.i, kind="stable"); I, J, dx = pg.i[o], pg.j[o], pg.dx[o]
kern = Kernel(2, 0.6, 1.8, True)
w = kern.w(np.einsum("ij,ij->i", dx, dx)); w0 = float(kern.w(np.array(0.0)))
M = np.random.default_rng(0).uniform(0.2, 0.6, (K, n))
def np_rho(M):
    out = np.empty_like(M)
    for k in range(K):
        m = M[k]
        out[k] = m * w0 + np.bincount(I, m[J] * w, n) + np.bincount(J, m[I] * w, n)
    return out
@jax.jit
def jx_rho(M, I, J, w):
    f = lambda m: m * w0 + jax.ops.segment_sum(m[J] * w, I, n, indices_are_sorted=True) + jax.ops.segment_sum(m[I] * w, J, n)
    return jax.vmap(f)(M)
args = [jnp.asarray(a) for a in (M, I, J, w)]
r1 = np_rho(M); r2 = np.asarray(jx_rho(*args))
print("N", n, "pairs", len(I), "max rel diff", np.abs(r1 - r2).max() / np.abs(r1).max())
for name, f in (("numpy bincount", lambda: np_rho(M)), ("jax segment_sum", lambda: jx_rho(*args).block_until_ready())):
    best = 1e9
    for _ in range(5):
        t = time.perf_counter(); f(); best = min(best, time.perf_counter() - t)
    print(f"{name:16s} {best*1e3:8.2f} ms  {best/(n*K)*1e9:8.1f} ns per particle-image")
