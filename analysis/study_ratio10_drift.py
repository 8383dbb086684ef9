#!/usr/bin/env python
"""Why the droplet endpoint of the density-ratio-10 scene drifts (issue 9, part 3), and
what a background pressure does to it.

Measured on inputs/scenes/droplet-2d-ratio10.toml (and, for comparison, the small
scene), with the fixed-position downhill flow of the path method (explicit Euler, as
``pyworkflow.path.endpoints.relax``):

1. the relaxation of endpoint B from the tanh droplet: the residual |b| (the flow's
   norm), F_h, the grid-scale part of the masses (the Fourier modes of the lattice
   masses with max(|k_x|, |k_y|) >= 3/4 of the lattice Nyquist wave number, after the
   state of smallest |b| is subtracted), where it sits (radius of its centroid from the
   droplet centre) and its exponential growth rate (a fit over the window where it grows);
2. the lowest eigenpairs of the mass Hessian of F_h on the constant-mass set at the
   best state (``pyworkflow.path.saddle.hessian_modes``): negative ones, their smoothness
   |B v|/|v| (~0.03 for the checkerboard, ~1 for a smooth mode) and their radius;
3. the linear growth rate of the downhill flow itself at that state: the rightmost
   eigenvalues of its Jacobian (Arnoldi on finite-difference Jacobian-vector products of
   the remapped rates (m, P) -> (b_m, b_P));
4. the same with a background pressure P0 added to the free energy, f -> f - P0:
   F_h -> F_h - P0 sum_i m_i/rho_i, which leaves the continuum unchanged (F - P0 |Omega|)
   but adds P0 to the pressure p = rho f' - f of the discrete model.  Here emulated on
   the Python side (:class:`BackgroundPressure`, an engine wrapper: the energy, mu and
   the SPH pressure force of the term, from the kernel matrices at the fixed positions;
   checked against finite differences); the pair style's ``pb P0`` keyword computes the
   same term in LAMMPS.

Usage::

    .venv/bin/python analysis/study_ratio10_drift.py [--steps 3000] [--p0 0 30]
        [--scene inputs/scenes/droplet-2d-ratio10.toml] [--path]

Writes analysis/out/ratio10_drift.json (and prints a table).  --path also runs the
string with P0 and without the scene's hand-tuned keys.  About 3-6 min.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.path import driver, endpoints  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.lammps.engine import ImageForces  # noqa: E402
from pyworkflow.fixedpos.flow import Flow  # noqa: E402
from pyworkflow.physics.kernel import Kernel  # noqa: E402
from pyworkflow.path.refine import to_toml  # noqa: E402

OUT = ROOT / "analysis" / "out"


class BackgroundPressure:
    """Engine wrapper adding -P0 sum_i m_i/rho_i to F_h (rho_i = sum_j m_j W_ij at the
    fixed positions): energy, mu_k = -P0 [1/rho_k - sum_i W_ik m_i/rho_i^2] and the SPH
    pressure force F_k = -P0 m_k sum_j m_j (1/rho_k^2 + 1/rho_j^2) grad W(r_k - r_j)."""

    def __init__(self, inner, scene, positions, p0):
        self.inner, self.p0 = inner, float(p0)
        k = Kernel.from_scene(scene)
        self.W, self.G = k.matrices(positions, positions, scene.box)
        self.WT = self.W.T.tocsr()

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def terms(self, m):
        rho = self.W @ m
        q = m / rho**2
        e = -self.p0 * float(np.sum(m / rho))
        mu = -self.p0 * (1.0 / rho - self.WT @ q)
        f = np.stack([-self.p0 * m * ((G @ m) / rho**2 + G @ q) for G in self.G], axis=1)
        return e, mu, f

    def evaluate_images(self, M, P, want_mu=False):
        fr = self.inner.evaluate_images(M, P, want_mu=want_mu)
        if self.p0 == 0:
            return fr
        fc, fe = fr.fc.copy(), fr.free_energy.copy()
        mu = None if fr.mu is None else fr.mu.copy()
        for k in range(len(M)):
            e, dmu, f = self.terms(M[k])
            fe[k] += e
            fc[k] += f
            if mu is not None:
                mu[k] += dmu
        return ImageForces(fc, fr.ff, fe, mu, fr.external, fr.fext, fr.phi)

    def evaluate(self, m, P):
        fr = self.evaluate_images(np.asarray(m)[None], np.asarray(P)[None], want_mu=True)
        return fr.fc[0], fr.ff[0], float(fr.potential[0]), fr.mu[0]


def check_background(scene, x, p0, seed=0):
    """Finite-difference check of BackgroundPressure.terms (energy vs mu and vs force)."""
    rng = np.random.default_rng(seed)
    n = len(x)
    bp = BackgroundPressure(None, scene, x, p0)
    m = scene.fluid.rho_mean * scene.particles.spacing ** scene.dimension * rng.uniform(0.7, 1.3, n)
    e, mu, f = bp.terms(m)
    v = rng.standard_normal(n)
    h = 1e-6
    fd = (bp.terms(m + h * v)[0] - bp.terms(m - h * v)[0]) / (2 * h)
    err_mu = abs(fd - mu @ v) / abs(fd)
    k = n // 3
    errs = []
    for a in range(scene.dimension):
        xp, xm = x.copy(), x.copy()
        xp[k, a] += h
        xm[k, a] -= h
        ep = BackgroundPressure(None, scene, xp, p0).terms(m)[0]
        em = BackgroundPressure(None, scene, xm, p0).terms(m)[0]
        errs.append(abs(-(ep - em) / (2 * h) - f[k, a]) / max(abs(f[k, a]), 1e-12))
    return float(err_mu), float(max(errs))


def lattice_index(geometry, spacing):
    """(i, j) lattice indices of a square 2D lattice and its shape."""
    x = geometry.positions
    idx = np.rint(x / spacing - 0.5).astype(int)
    shape = tuple(int(i) for i in idx.max(axis=0) + 1)
    return idx, shape


def grid_scale(m, idx, shape, frac=0.75):
    """Grid-scale part of lattice masses: modes with max(|k_x|,|k_y|) >= frac * Nyquist."""
    A = np.zeros(shape)
    A[tuple(idx.T)] = m
    F = np.fft.fft2(A)
    kx = np.abs(np.fft.fftfreq(shape[0])) * 2  # 1 at Nyquist
    ky = np.abs(np.fft.fftfreq(shape[1])) * 2
    mask = np.maximum(kx[:, None], ky[None, :]) >= frac
    hp = np.real(np.fft.ifft2(np.where(mask, F, 0.0)))
    return hp[tuple(idx.T)]


def radial(vec, geometry, centre):
    """Centroid radius of |vec|^2 around ``centre`` (length)."""
    dx = geometry.positions - centre
    box = geometry.box
    dx -= box * np.round(dx / box)
    r = np.sqrt(np.sum(dx * dx, axis=1))
    w = vec * vec
    return float(np.sum(w * r) / np.sum(w))


def relax_record(flow, geometry, m, dt, steps, every, spacing, centre):
    """Explicit-Euler downhill flow from (m, 0) recording |b|, F_h, min mass; returns the
    record, the state of smallest |b| after the first 10 % of the steps, and masses every
    ``every`` steps (for the grid-scale analysis)."""
    n, d = len(m), geometry.dim
    M, P = m[None].copy(), np.zeros((1, n, d))
    rec = dict(step=[], b=[], F=[], mmin=[])
    snaps = []
    best = None
    stop = "steps"
    for it in range(steps + 1):
        fr = flow.forces(M, P)
        bm, bP = flow.rates(M, P, fr, [1.0])
        b = float(flow.norm(bm, bP)[0])
        if it % every == 0:
            rec["step"].append(it)
            rec["b"].append(b)
            rec["F"].append(float(fr.free_energy[0]))
            rec["mmin"].append(float(M.min()))
            snaps.append(M[0].copy())
        if it >= steps // 10 and (best is None or b < best[0]):
            best = (b, M[0].copy(), P[0].copy(), it)
        if not np.isfinite(b):
            stop = "nan"
            break
        M2 = M + dt * bm
        if np.any(M2 <= 0):
            stop = f"non-positive mass at step {it + 1}"
            break
        M, P = M2, P + dt * bP
    return rec, best, snaps, stop


def growth_fit(t, a):
    """Exponential rate of a(t) over its last doubling-free rise: fit log a on the
    window from the minimum of a to its end (at least 5 points)."""
    a = np.asarray(a)
    t = np.asarray(t)
    i0 = int(np.argmin(a))
    if len(a) - i0 < 5 or a[-1] < 2 * a[i0]:
        return None, i0
    s, _ = np.polyfit(t[i0:], np.log(a[i0:]), 1)
    return float(s), i0


def flow_growth(flow, m, P, k=4, eps=1e-6):
    """Rightmost eigenvalues of the Jacobian of the downhill rate map (m, P) -> (b_m, b_P)
    at (m, P), by Arnoldi on central differences (2 force evaluations per product)."""
    from scipy.sparse.linalg import LinearOperator, eigs

    n, d = P.shape
    scale_m, scale_P = float(np.mean(m)), float(np.mean(m)) * 1.0

    def rates(mm, PP):
        fr = flow.forces(mm[None], PP[None])
        bm, bP = flow.rates(mm[None], PP[None], fr, [1.0])
        return np.concatenate([bm[0] / scale_m, bP[0].ravel() / scale_P])

    def jv(v):
        dm, dP = v[:n] * scale_m, v[n:].reshape(n, d) * scale_P
        return (rates(m + eps * dm, P + eps * dP) - rates(m - eps * dm, P - eps * dP)) / (2 * eps)

    from scipy.sparse.linalg import ArpackNoConvergence

    A = LinearOperator((n * (d + 1), n * (d + 1)), matvec=jv, dtype=float)
    try:
        vals, vecs = eigs(A, k=k, which="LR", tol=1e-4, maxiter=300)
    except ArpackNoConvergence as e:
        vals, vecs = e.eigenvalues, e.eigenvectors
        if len(vals) == 0:
            raise
    o = np.argsort(-vals.real)
    return vals[o], vecs[:, o]


def hessian_lowest(su, m, k=3, h=1e-6, maxiter=600):
    """Lowest eigenpairs of the constant-mass mass Hessian of F_h (as
    ``saddle.hessian_modes``), with a bounded Lanczos: on no convergence the converged
    ones are returned."""
    from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

    from pyworkflow.path import saddle

    n = len(m)

    def php(v):
        v = v - v.mean()
        _, mp = saddle.chemical_potential(su, m + h * v)
        _, mm = saddle.chemical_potential(su, m - h * v)
        w = (mp - mm) / (2 * h)
        return w - w.mean()

    A = LinearOperator((n, n), matvec=php, dtype=float)
    try:
        w, V = eigsh(A, k=k, which="SA", tol=1e-5, maxiter=maxiter)
    except ArpackNoConvergence as e:
        w, V = e.eigenvalues, e.eigenvectors
    o = np.argsort(w)
    w, V = w[o], V[:, o]
    smooth = np.linalg.norm(su.geometry.B @ V, axis=0) / np.linalg.norm(V, axis=0)
    return w, smooth, V


def analyse(scene, p0, steps, every, hessian_k=4):
    t0 = time.perf_counter()
    su = driver.setup(scene)
    g = su.geometry
    if p0:
        su.engine = BackgroundPressure(su.engine, scene, g.positions, p0)
        su.flow = Flow(g, su.engine, su.flow.lam)
    pa = scene.path
    dt = pa.dt if pa.relax_dt == "auto" else pa.relax_dt
    centre = endpoints.droplet_centre(scene)
    m0, _ = endpoints.KINDS["droplet"].initial(scene, g)
    rec, best, snaps, stop = relax_record(su.flow, g, m0, dt, steps, every, scene.particles.spacing, centre)
    idx, shape = lattice_index(g, scene.particles.spacing)
    b_best, m_best, P_best, it_best = best
    amp, rad = [], []
    for s in snaps:
        hp = grid_scale(s - m_best, idx, shape)
        amp.append(float(np.sqrt(np.mean(hp * hp))))
        rad.append(radial(hp, g, centre) if amp[-1] > 0 else float("nan"))
    t = np.asarray(rec["step"]) * dt
    rate, i0 = growth_fit(t, amp)
    # Hessian of F_h over masses at the best state
    from pyworkflow.path import saddle

    try:
        w, smooth, V = hessian_lowest(su, m_best, k=hessian_k)
        hrad = [radial(V[:, j], g, centre) for j in range(V.shape[1])]
    except Exception as e:  # noqa: BLE001 - partial answers are recorded
        print(f"  Hessian: {type(e).__name__}: {e}", flush=True)
        w, smooth, hrad = np.array([]), np.array([]), []
    # growth rate of the flow at the best state
    try:
        ev, evec = flow_growth(su.flow, m_best, P_best, k=3)
        n = len(m_best)
        grow = [dict(re=float(e.real), im=float(e.imag),
                     smooth=float(np.linalg.norm(g.B @ np.real(evec[:n, j])) / max(np.linalg.norm(np.real(evec[:n, j])), 1e-300)),
                     radius=radial(np.real(evec[:n, j]), g, centre)) for j, e in enumerate(ev)]
    except Exception as e:  # noqa: BLE001
        grow = [dict(error=f"{type(e).__name__}: {e}")]
    fl = scene.fluid
    model = fl.free_energy
    r = np.linspace(fl.rho_v, fl.rho_l, 20001)
    p = model.p(r) + p0
    neg = r[p < 0]
    su.close()
    return dict(scene=scene.name, p0=p0, dt=dt, steps=steps, stop=stop,
                best_iteration=it_best, best_residual_rel=b_best / rec["b"][0],
                final_residual_rel=rec["b"][-1] / rec["b"][0], record=rec, grid_amplitude=amp,
                grid_radius=rad, growth_rate_measured=rate, growth_window_start=float(t[i0]),
                hessian=[dict(value=float(a), smooth=float(b), radius=c) for a, b, c in zip(w, smooth, hrad)],
                hessian_negative=int(np.sum(w < 0)), flow_eigen=grow,
                p_min=float(p.min()), p_negative_band=[float(neg.min()), float(neg.max())] if len(neg) else None,
                wall_time=time.perf_counter() - t0)


def run_path_with(scene, p0, out):
    """The path of ``scene`` with the background pressure (wrapper engine)."""
    su = driver.setup(scene)
    if p0:
        su.engine = BackgroundPressure(su.engine, scene, su.geometry.positions, p0)
        su.flow = Flow(su.geometry, su.engine, su.flow.lam)
    t = time.perf_counter()
    try:
        st = driver.run_path(scene, out, quiet=True, su=su)
    finally:
        su.close()
    H = np.asarray(st.energy)
    ts = int(st.saddle_index)
    mono_up = bool(np.all(np.diff(H[: ts + 1]) > 0))
    mono_down = bool(np.all(np.diff(H[ts:]) < 0))
    return dict(p0=p0, barrier=float(st.barrier), converged=bool(st.converged), iterations=int(st.iteration),
                residual=float(st.residual), residual_B=float(st.residual_B), saddle_index=ts,
                monotone_before=mono_up, monotone_after=mono_down,
                dip_below_B=float(H[-1] - H[ts:].min()), wall_time=time.perf_counter() - t,
                energy=[float(x) for x in H])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default=str(ROOT / "inputs" / "scenes" / "droplet-2d-ratio10.toml"))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--every", type=int, default=20)
    ap.add_argument("--p0", type=float, nargs="*", default=[0.0, 30.0])
    ap.add_argument("--small", action="store_true", help="also the small scene (P0 = 0)")
    ap.add_argument("--path", action="store_true", help="also the path with each P0")
    ap.add_argument("--append", action="store_true", help="add to the existing output file")
    ap.add_argument("--out", default=str(OUT / "ratio10_drift.json"))
    a = ap.parse_args()
    scene = S.load(a.scene)
    res = dict(runs=[], checks={}, paths=[])
    if a.append and Path(a.out).exists():
        res = json.loads(Path(a.out).read_text())
    su = driver.setup(scene)
    x = su.geometry.positions
    su.close()
    res["checks"]["background_fd"] = check_background(scene, x, 10.0)
    print(f"background-pressure term against finite differences: mu {res['checks']['background_fd'][0]:.1e}, "
          f"force {res['checks']['background_fd'][1]:.1e} (relative)", flush=True)
    cases = [(scene, p0) for p0 in a.p0]
    if a.small:
        cases.append((S.load(ROOT / "inputs" / "scenes" / "droplet-2d-small.toml"), 0.0))
    for sc, p0 in cases:
        r = analyse(sc, p0, a.steps, a.every)
        res["runs"].append(r)
        neg = [h for h in r["hessian"] if h["value"] < 0]
        print(f"{sc.name} P0 = {p0:g}: relaxation stop '{r['stop']}', best |b|/|b0| {r['best_residual_rel']:.2e} "
              f"at step {r['best_iteration']}, final {r['final_residual_rel']:.2e}; grid-scale growth rate "
              f"{r['growth_rate_measured']} /time (from t = {r['growth_window_start']:g}); "
              f"p + P0 < 0 on {r['p_negative_band']} (min {r['p_min']:.3g}); "
              f"Hessian: {r['hessian_negative']} negative of {len(r['hessian'])}: "
              + ", ".join(f"{h['value']:.3g} (smooth {h['smooth']:.2f}, r {h['radius']:.2f})" for h in r["hessian"])
              + "; flow eigenvalues: "
              + ", ".join(f"{e.get('re', float('nan')):.3g}{e.get('im', 0):+.2g}i (smooth {e.get('smooth', float('nan')):.2f}, r {e.get('radius', float('nan')):.2f})"
                          for e in r["flow_eigen"])
              + f"  [{r['wall_time']:.0f} s]", flush=True)
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(res, indent=1))
    if a.path:
        import tempfile

        for p0 in a.p0:
            text = scene.source
            sc = S.parse(text)
            # no hand-tuned keys: defaults for dt, relax_patience, tol; the scene's dt is
            # kept only where the default blows up (recorded)
            for key, default in (("relax_patience", "auto"), ("tol", 1e-3), ("max_iter", 4000)):
                setattr(sc.path, key, default)
            sc = S.parse(f"# {scene.name} without hand-tuned keys\n" + to_toml(sc))
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    pr = run_path_with(sc, p0, str(Path(tmp) / "p.h5"))
                except Exception as e:  # noqa: BLE001
                    pr = dict(p0=p0, error=f"{type(e).__name__}: {e}")
            res["paths"].append(pr)
            print(f"path P0 = {p0:g}: {({k: v for k, v in pr.items() if k != 'energy'})}", flush=True)
            Path(a.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
