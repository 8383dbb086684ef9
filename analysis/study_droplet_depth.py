#!/usr/bin/env python
"""The droplet's depth H_B - H_A of the particle model against the continuum: is its
error the discrete surface tension?  (Issue 19, item 7.)

On the density-ratio-10 scene the path's barrier is within 0.6 % of the continuum at
spacing 0.5, but the droplet's depth is -42.43 against -34.63 (+22.5 %).  The depth is
a small difference of bulk and surface terms (2 pi R gamma = 558 there), so a 1.4 %
error in the tension would explain it.  This study measures, per refinement level
(spacing h = h_0/r; sigma/h, rc/sigma, the quadrature and the penalty rule fixed as in
``pyworkflow refine``):

1. the *discrete flat-interface tension* gamma_h of the particle model at fixed
   positions, as ``analysis/study_laplace.py`` does for moving particles but with the
   path's free energy: a periodic slab (two flat interfaces; normal along a lattice axis,
   0 deg, box 6 x 32, and along the diagonal, 45 deg, box 32 x 32), masses from the tanh
   profile, then F_h + penalty minimized over the masses at fixed total mass
   (:func:`pyworkflow.path.endpoints.minimize`, as endpoint B).  For the double well the
   coexisting bulk phases have f = 0, mu = 0, p = 0 in the discrete model too (uniform
   masses: rho_i = c m_i / V_i, so its bulk free energy density is f(c rho)/c, which
   vanishes at rho = rho_v/c, rho_l/c), so gamma_h = F_slab / (interface length)
   exactly.  ``gamma_h_remap``: the same for the tanh masses before the minimization
   (the consistency error of F_h on a smooth profile, no relaxation);
2. the *bulk terms*: c - 1 = h^d sum_j W(r_j) - 1 (the lattice sum of the kernel), which
   changes a state's bulk free energy by (c - 1) int p(rho) dx to first order;
3. the droplet endpoint B and the uniform state A exactly as the path computes them
   (``driver.relax_endpoints``): depth H_B - H_A, its error against the continuum, the
   penalty's share of H_B;
4. the *prediction*: Delta depth = P_B (gamma_h - gamma) + (c - 1)[int p(rho_B) - V p(rho_mean)]
   with P_B = 2 pi R_B (4 pi R_B^2 in 3D), R_B the equimolar radius of the continuum
   droplet; the same for the barrier with the continuum nucleus (the measured barrier
   from ``analysis/out/refine/NAME.json`` when present);
5. the *droplet-size series*: the same endpoint B in the same box for several mean
   densities (droplet radii), particle minus continuum, fitted as
   Delta F_B - bulk term = Delta gamma_eff * P_B + K: the tension the droplets actually
   see (slope) and an R-independent part (K; in 2D a curvature term 2 pi gamma delta
   has that form).

Usage::

    .venv/bin/python analysis/study_droplet_depth.py [--scenes droplet-2d-ratio10 droplet-2d-small]
        [--factors 1 1.25 1.5 2] [--series-factors F ...] [--radii 0.9 1 1.15 1.3 1.5] [--no-series]

Writes analysis/out/droplet_depth/NAME.json per scene (consumed by
``analysis/make_report.py``) and prints the tables.  Units: lj (energy, length).
Wall time with the defaults (minimizations only, no string; this 2-core machine, shared,
load ~2): 4.2 min for droplet-2d-ratio10, 1.3 min for droplet-2d-small.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.continuum import solver as C  # noqa: E402
from pyworkflow.path import driver  # noqa: E402
from pyworkflow.path import endpoints as E  # noqa: E402
from pyworkflow.lammps import engine as EN  # noqa: E402
from pyworkflow.path import refine as R  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.physics.kernel import Kernel  # noqa: E402

OUT = ROOT / "analysis" / "out"
SCENES = ROOT / "inputs" / "scenes"

SLAB_0 = (6.0, 32.0)  # box of the 0-degree slab (normal along y)
SLAB_45 = 32.0  # square box of the 45-degree slab


# -- the continuum side -----------------------------------------------------------------

def continuum_droplet(scene, rho_mean=None, points_per_width=4.0):
    """Continuum droplet minimum and uniform state of the scene's box at ``rho_mean``
    (default the scene's): dict(F_uniform, F_droplet, rho (grid field), grid)."""
    fl = scene.fluid
    model = fl.free_energy
    rm = fl.rho_mean if rho_mean is None else rho_mean
    g = C.Grid(scene.box, C.grid_for(scene.box, model.width(fl.kappa), points_per_width))
    sol = C.Solver(model, fl.kappa, g, rm)
    rho, _ = sol.flow(sol.tanh_droplet(sol.mass_balance_radius()), tol=1e-4, max_iter=5000)
    nb = sol.newton(rho, tol=1e-11)
    if not nb.converged:
        raise RuntimeError(f"continuum droplet at rho_mean {rm} did not converge")
    return dict(F_uniform=float(sol.F.energy(sol.uniform())), F_droplet=float(sol.F.energy(nb.rho)),
                rho=nb.rho, grid=g, solver=sol)


def equimolar(rho, grid):
    """Equimolar radius (length) and interface measure P (2 pi R in 2D, 4 pi R^2 in 3D)
    of a droplet field: excess mass over the far density, divided by the jump to the
    centre density."""
    lo, hi = float(rho.min()), float(rho.max())
    ex = float(grid.integrate(rho - lo)) / (hi - lo)
    if grid.dim == 2:
        Rr = math.sqrt(ex / math.pi)
        return Rr, 2 * math.pi * Rr
    Rr = (3 * ex / (4 * math.pi)) ** (1 / 3)
    return Rr, 4 * math.pi * Rr * Rr


def bulk_integral(model, rho, grid):
    """int p(rho) dx: the first-order change of a state's bulk free energy per unit
    (c - 1) when f(rho) becomes f(c rho)/c."""
    return float(grid.integrate(rho * model.df(rho) - model.f(rho)))


# -- the particle side ------------------------------------------------------------------

def with_keys(scene, **kw):
    """The scene with [fluid] / [particles] / top-level keys replaced (a parsed copy)."""
    txt = R.to_toml(scene)
    for k, v in kw.items():
        txt = re.sub(rf"(?m)^{k} = .*$", f"{k} = {R._toml_value(v)}", txt)
    return S.parse(txt)


def lattice_sum(scene):
    """c = h^d sum_j W(|r_j|) over the lattice (1 in the continuum)."""
    pa = scene.particles
    k = Kernel.from_scene(scene)
    h = pa.spacing
    n = int(math.ceil(pa.rc / h)) + 1
    ax = np.arange(-n, n + 1) * h
    if scene.dimension == 2:
        X = np.stack(np.meshgrid(ax, ax, indexing="ij"), -1).reshape(-1, 2)
    else:
        X = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    if pa.lattice != "square":
        raise ValueError("lattice_sum: square lattices only")
    return float(h ** scene.dimension * k.w(np.einsum("ij,ij->i", X, X)).sum())


def energy_split(su, m):
    """(F_h + penalty, F_h alone) at masses m, P = 0."""
    P0 = np.zeros((1, len(m), su.geometry.dim))
    eps = su.engine.stabilize
    H = float(su.flow.forces(m[None], P0).potential[0])
    su.engine.set_stabilize(0.0)
    try:
        F0 = float(su.flow.forces(m[None], P0).potential[0])
    finally:
        su.engine.set_stabilize(eps)
    return H, F0


def slab_tension(level, eps, tilt):
    """Discrete flat-interface tension of the level's particle model (2D)."""
    fl = level.fluid
    rv, rl = fl.rho_v, fl.rho_l
    box = (SLAB_45, SLAB_45) if tilt else SLAB_0
    sc = with_keys(level, box=[float(b) for b in box], rho_mean=0.5 * (rv + rl), stabilize=float(eps))
    su = driver.setup(sc)
    try:
        x, V = su.geometry.positions, su.geometry.volume
        w = fl.free_energy.width(fl.kappa)
        if tilt:
            s, lam, length = (x[:, 0] + x[:, 1]) / math.sqrt(2), box[0] / math.sqrt(2), 2 * math.sqrt(2) * box[0]
        else:
            s, lam, length = x[:, 1], box[1], 2 * box[0]
        s = np.mod(s, lam)
        rho = rv + 0.5 * (rl - rv) * (np.tanh((s - lam / 4) / w) - np.tanh((s - 3 * lam / 4) / w))
        m0 = rho * V
        H0, _ = energy_split(su, m0)
        t = time.perf_counter()
        m, _, info = E.minimize(su.flow, m0, tol=1e-4)  # (the tolerance only flags it)
        H, F0 = energy_split(su, m)
        r = m / V
        return dict(angle=45 if tilt else 0, box=list(box), particles=int(len(m)),
                    gamma_h=H / length, gamma_h_remap=H0 / length, penalty_share=(H - F0) / length,
                    converged=bool(info["converged"]), residual=float(info["residual"]),
                    evaluations=int(info["iterations"]), rho_min=float(r.min()), rho_max=float(r.max()),
                    ran_away=bool(r.min() < 0.5 * rv), wall_time=time.perf_counter() - t)
    finally:
        su.close()


def particle_endpoints(level):
    """H_A, H_B of the level scene as the path computes them, the penalty's share of
    H_B and the penalty eps."""
    su = driver.setup(level)
    try:
        t = time.perf_counter()
        e = driver.relax_endpoints(su, quiet=True, scene=level)
        HA, _ = energy_split(su, e["A"]["m"])
        HB, FB = energy_split(su, e["B"]["m"])
        return dict(H_A=HA, H_B=HB, depth=HB - HA, penalty_B=HB - FB, eps=float(su.engine.stabilize),
                    residual_B=float(e["B"]["info"]["residual"]), stop_B=e["B"]["info"]["stop"],
                    particles=int(su.geometry.n), wall_time=time.perf_counter() - t)
    finally:
        su.close()


# -- the study --------------------------------------------------------------------------

def fit_line(x, y):
    A = np.vstack([x, np.ones_like(x)]).T
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - (a * x + b)
    return float(a), float(b), float(np.max(np.abs(res))) if len(x) > 2 else 0.0


def series_means(scene, multipliers=(0.9, 1.0, 1.15, 1.3, 1.5)):
    """Mean densities for droplets of about q R_B (q in ``multipliers``), from the
    scene's own droplet by mass balance with its far and centre densities."""
    fl = scene.fluid
    ref = continuum_droplet(scene)
    rho = ref["rho"]
    lo, hi = float(rho.min()), float(rho.max())
    R0, _ = equimolar(rho, ref["grid"])
    V = float(np.prod(scene.box))
    out = []
    for q in multipliers:
        if q == 1.0:
            out.append(fl.rho_mean)
            continue
        Rr = q * R0
        vol = math.pi * Rr * Rr if scene.dimension == 2 else 4 / 3 * math.pi * Rr**3
        out.append(lo + (hi - lo) * vol / V)
    return out


def run_scene(name, factors, series_factors, do_series=True, multipliers=(0.9, 1.0, 1.15, 1.3, 1.5)):
    scene = S.load(SCENES / f"{name}.toml")
    fl = scene.fluid
    model = fl.free_energy
    gamma = model.tension(fl.kappa)
    t0 = time.perf_counter()
    shape = C.grid_for(scene.box, model.width(fl.kappa), 4.0)
    ref = C.solve(model, fl.kappa, scene.box, fl.rho_mean, shape, hessian=False)
    g = ref.grid
    RB, PB = equimolar(ref.rho_droplet, g)
    rs = ref.rho_saddle
    Rs, Ps = equimolar(rs, g)
    V = float(np.prod(scene.box))
    pA = V * float(fl.rho_mean * model.df(fl.rho_mean) - model.f(fl.rho_mean))
    pB = bulk_integral(model, ref.rho_droplet, g)
    pS = bulk_integral(model, rs, g)
    cont = dict(gamma=gamma, F_uniform=ref.F_uniform, F_droplet=ref.F_droplet, F_saddle=ref.F_saddle,
                barrier=ref.barrier, droplet_depth=ref.F_droplet - ref.F_uniform,
                reverse_barrier=ref.F_saddle - ref.F_droplet, R_B=RB, P_B=PB, R_saddle=Rs, P_saddle=Ps,
                int_p_uniform=pA, int_p_droplet=pB, int_p_saddle=pS, grid=list(g.shape),
                gamma_P_B=gamma * PB)
    print(f"\n== {name}: continuum gamma {gamma:.6g}, depth {cont['droplet_depth']:.6f}, barrier "
          f"{cont['barrier']:.6f}, reverse {cont['reverse_barrier']:.6f}; droplet R_B {RB:.4f} "
          f"(gamma P_B = {gamma * PB:.4g}), nucleus R* {Rs:.4f} (gamma P* = {gamma * Ps:.4g})", flush=True)
    rf = None
    p = OUT / "refine" / f"{name}.json"
    if p.exists():
        rf = json.loads(p.read_text())
    rf_levels = {round(lv["spacing"], 10): lv for lv in (rf or {}).get("levels", [])}
    rows = []
    print(" h       N      c-1        gamma_h(0°)            gamma_h(45°)          "
          "depth      err      pred(tension+bulk)  meas/pred   barrier err  pred", flush=True)
    for f in factors:
        lv_sc = R.level_scene(scene, f)
        h = lv_sc.particles.spacing
        eps = EN.stabilize_eps(lv_sc)
        c = lattice_sum(lv_sc)
        row = dict(factor=f, spacing=h, eps=eps, c_minus_1=c - 1)
        if scene.dimension == 2:
            row["slab_0"] = slab_tension(lv_sc, eps, tilt=False)
            row["slab_45"] = slab_tension(lv_sc, eps, tilt=True)
        ep = particle_endpoints(lv_sc)
        row.update(ep)
        row["error_depth"] = ep["depth"] - cont["droplet_depth"]
        row["rel_error_depth"] = row["error_depth"] / cont["droplet_depth"]
        row["error_H_A"] = ep["H_A"] - cont["F_uniform"]
        row["error_H_B"] = ep["H_B"] - cont["F_droplet"]
        row["bulk_pred_A"] = (c - 1) * pA
        row["bulk_pred_depth"] = (c - 1) * (pB - pA)
        if scene.dimension == 2:
            s0, s45 = row["slab_0"], row["slab_45"]
            good = [s for s in (s0, s45) if s["converged"] and not s["ran_away"]]
            g_h = float(np.mean([s["gamma_h"] for s in good])) if good else float("nan")
            row["gamma_h"] = g_h
            row["dgamma"] = g_h - gamma
            row["dgamma_rel"] = (g_h - gamma) / gamma
            row["tension_pred_depth"] = PB * (g_h - gamma)
            row["pred_depth"] = row["tension_pred_depth"] + row["bulk_pred_depth"]
            row["tension_pred_barrier"] = Ps * (g_h - gamma)
            row["pred_barrier"] = row["tension_pred_barrier"] + (c - 1) * (pS - pA)
        lvr = rf_levels.get(round(h, 10))
        if lvr is not None:
            row["barrier"] = lvr["barrier"]
            row["error_barrier"] = lvr["barrier"] - cont["barrier"]
            row["reverse_barrier"] = lvr["reverse_barrier"] if "reverse_barrier" in lvr else None
        rows.append(row)
        s0txt = s45txt = ""
        if scene.dimension == 2:
            def st(s):
                tag = "" if s["converged"] and not s["ran_away"] else (" RAN AWAY" if s["ran_away"] else " n.c.")
                return f"{s['gamma_h']:.5f} ({(s['gamma_h'] - gamma) / gamma:+.2%}){tag}"
            s0txt, s45txt = st(row["slab_0"]), st(row["slab_45"])
        pred = row.get("pred_depth", float("nan"))
        bt = (f"{row['error_barrier']:+.4f}  {row.get('pred_barrier', float('nan')):+.4f}"
              if "error_barrier" in row else "—")
        ratio = row["error_depth"] / pred if pred == pred and pred else float("nan")
        print(f" {h:.4f} {ep['particles']:6d} {c - 1:+.2e}  {s0txt:22s} {s45txt:22s} {ep['depth']:.5f} "
              f"{row['error_depth']:+.4f}  {pred:+.4f}            {ratio:.3f}       {bt}", flush=True)
    out = dict(scene=name, continuum=cont, levels=rows, units="lj (energy, length)")
    if len(rows) >= 2:
        # the depth needs the endpoints only (no string): refine's extrapolation of it over
        # every level here, and the local orders of its error against the continuum
        hs = [r["spacing"] for r in rows]
        rich = R.richardson(hs, [r["depth"] for r in rows])
        rich["error_extrapolated"] = (rich["extrapolated"] - cont["droplet_depth"]) / cont["droplet_depth"]
        e = [abs(r["error_depth"]) for r in rows]
        rich["local_orders"] = [math.log(e[i] / e[i + 1]) / math.log(hs[i] / hs[i + 1])
                                for i in range(len(rows) - 1) if e[i] > 0 and e[i + 1] > 0]
        out["depth_richardson"] = rich
        print(f" depth over h = {', '.join(f'{x:.4g}' for x in hs)}: Richardson (refine.richardson) "
              f"{rich['extrapolated']:.5f} +- {rich['error_estimate']:.2g}, order {rich['order']:.3g} "
              f"({'observed' if rich['order_observed'] else 'assumed'}), error {rich['error_extrapolated']:+.3%}; "
              f"local orders of the error against the continuum "
              + ", ".join(f"{p:.2f}" for p in rich["local_orders"]), flush=True)
    if do_series:
        means = series_means(scene, multipliers)
        out["series"] = []
        for f in series_factors:
            lv_sc = R.level_scene(scene, f)
            c = lattice_sum(lv_sc)
            pts = []
            for rm in means:
                sc = with_keys(lv_sc, rho_mean=float(rm))
                try:
                    cd2 = continuum_droplet(sc)
                    ep = particle_endpoints(sc)
                except Exception as e:  # noqa: BLE001 - a droplet that dissolves at this mass
                    print(f"  rho_mean {rm:.4f}: {type(e).__name__}: {e}", flush=True)
                    continue
                Rr, Pr = equimolar(cd2["rho"], cd2["grid"])
                pb = bulk_integral(model, cd2["rho"], cd2["grid"])
                pa_ = V * float(rm * model.df(rm) - model.f(rm))
                dB = ep["H_B"] - cd2["F_droplet"]
                dA = ep["H_A"] - cd2["F_uniform"]
                pts.append(dict(rho_mean=float(rm), R_B=Rr, P_B=Pr, dF_B=dB, dF_A=dA,
                                bulk_B=(c - 1) * pb, bulk_A=(c - 1) * pa_,
                                depth=ep["depth"], depth_continuum=cd2["F_droplet"] - cd2["F_uniform"],
                                eps=ep["eps"], stop_B=ep["stop_B"]))
            # fit only the droplets of the level's own penalty: where the minimization ran
            # away and the driver raised eps (large droplets at h = 0.5 on the ratio-10
            # scene: their flatter interfaces), the model is another one
            eps0 = EN.stabilize_eps(lv_sc)
            same = [q for q in pts if abs(q["eps"] - eps0) <= 1e-12 * eps0]
            x = np.array([q["P_B"] for q in same])
            y = np.array([q["dF_B"] - q["bulk_B"] for q in same])
            a, b, mres = fit_line(x, y) if len(same) >= 2 else (float("nan"), float("nan"), float("nan"))
            srow = dict(factor=f, spacing=lv_sc.particles.spacing, points=pts, dgamma_eff=a,
                        dgamma_eff_rel=a / gamma, K=b, fit_max_residual=mres, fitted=len(same), eps=eps0)
            lvrow = next((r for r in rows if r["factor"] == f), None)
            if lvrow is not None and "dgamma" in lvrow:
                srow["dgamma_slab"] = lvrow["dgamma"]
                if b == b:  # the level's prediction with the droplets' R-independent part K
                    lvrow["K"] = b
                    lvrow["pred_depth_K"] = lvrow["pred_depth"] + b
                    lvrow["pred_barrier_K"] = lvrow["pred_barrier"] + b
            out["series"].append(srow)
            print(f" series h {lv_sc.particles.spacing:.4f} ({len(same)} of {len(pts)} droplets at eps "
                  f"{eps0:.4g}, fitted): R_B " + ", ".join(f"{q['R_B']:.3f}" + ("" if q in same else "*") for q in pts)
                  + "; dF_B - bulk " + ", ".join(f"{q['dF_B'] - q['bulk_B']:+.4f}" for q in pts)
                  + f"; fit: dgamma_eff {a:+.5f} ({a / gamma:+.3%}), K {b:+.4f}, max residual {mres:.1e}"
                  + (f"; slab dgamma {srow['dgamma_slab']:+.5f}" if "dgamma_slab" in srow else ""), flush=True)
    if any("K" in r for r in rows):
        print(" h       depth error: measured  P_B dgamma + bulk + K = predicted | barrier error: measured  "
              "P* dgamma + bulk + K = predicted", flush=True)
        for r in rows:
            if "K" not in r:
                continue
            bs = (f"{r['error_barrier']:+.4f}  {r['tension_pred_barrier']:+.4f} {r['pred_barrier'] - r['tension_pred_barrier']:+.4f} "
                  f"{r['K']:+.4f} = {r['pred_barrier_K']:+.4f}" if "error_barrier" in r else "—")
            print(f" {r['spacing']:.4f}  {r['error_depth']:+.4f}  {r['tension_pred_depth']:+.4f} {r['bulk_pred_depth']:+.4f} "
                  f"{r['K']:+.4f} = {r['pred_depth_K']:+.4f} | {bs}", flush=True)
    out["wall_time"] = time.perf_counter() - t0
    out["load"] = os.getloadavg()[0]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="*", default=["droplet-2d-ratio10", "droplet-2d-small"])
    ap.add_argument("--factors", type=float, nargs="*", default=[1.0, 1.25, 1.5, 2.0])
    ap.add_argument("--series-factors", type=float, nargs="*", default=None,
                    help="levels of the droplet-size series (default: every one of --factors)")
    ap.add_argument("--radii", type=float, nargs="*", default=[0.9, 1.0, 1.15, 1.3, 1.5],
                    help="droplet radii of the series, in units of the scene droplet's")
    ap.add_argument("--no-series", action="store_true")
    a = ap.parse_args()
    d = OUT / "droplet_depth"
    d.mkdir(parents=True, exist_ok=True)
    for name in a.scenes:
        res = run_scene(name, a.factors, a.factors if a.series_factors is None else a.series_factors,
                        not a.no_series, tuple(a.radii))
        p = d / f"{name}.json"
        p.write_text(json.dumps(res, indent=1))
        print(f"{p} ({res['wall_time']:.0f} s)")


if __name__ == "__main__":
    main()
