#!/usr/bin/env python
"""Generate analysis/REPORT.md (tables and figures) from the studies' outputs in
analysis/out/ (issue 9, part 6).  One command::

    .venv/bin/python analysis/make_report.py [--out analysis/REPORT.md]

It only reads JSON files written by the studies (nothing is recomputed); a study that
has not been run leaves its section saying so.  Figures go to analysis/out/report/.
The studies and their commands:

* continuum references: ``python -m pyworkflow continuum SCENE.toml -o
  analysis/out/continuum/NAME.json`` (or ``analysis/study_error_runtime.py``, which
  caches them there);
* error against run time of the path: ``analysis/study_error_runtime.py``
  (analysis/out/error_runtime/NAME.SWEEP.json);
* the discrete saddle over refinement: ``analysis/study_discrete_saddle.py``
  (analysis/out/discrete_saddle/NAME[TAG].json);
* refine: ``python -m pyworkflow refine SCENE.toml -o analysis/out/refine/NAME.json``;
* stability map: ``analysis/study_stability.py`` (analysis/out/stability/CASE.json);
* the ratio-10 drift: ``analysis/study_ratio10_drift.py`` (analysis/out/ratio10_drift.json);
* dynamics errors: ``analysis/study_dynamics_error.py`` (analysis/out/dynamics_error.json);
* the droplet's depth against the discrete tension: ``analysis/study_droplet_depth.py``
  (analysis/out/droplet_depth/NAME.json).

Imports only numpy and matplotlib (and pyworkflow.path.refine for the extrapolation).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OUT = ROOT / "analysis" / "out"
FIG = OUT / "report"


def load(p):
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError):
        return None


def fmt(x, f="{:.4g}"):
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return "—"
    try:
        return f.format(x)
    except (ValueError, TypeError):
        return str(x)


def pct(x, digits=2):
    return "—" if x is None else f"{100 * x:+.{digits}f} %"


def table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def rel(p):
    return str(Path(p).relative_to(ROOT / "analysis"))


# -- sections ------------------------------------------------------------------------------

def summary_section(md):
    """Per scene: the closing note of issue 9 (best error and its cost, order, floor)."""
    md.append("## Summary per scene\n")
    md.append("Best error = the smallest |B − B_continuum|/B_continuum of any run (string path, "
              "Newton–Krylov on F_h, or `refine`), with its wall time and particle count; order = "
              "observed between the two finest Newton levels with rc = 3σ against the rc = 3σ limit "
              "(`floor`), and with the tapered kernel / rc = 4σ against the continuum.  `floor` = the "
              "continuum barrier with κ(1 − ε)² (`analysis/study_cutoff_floor.py`): where the default "
              "kernel converges to.\n")
    floor = {}
    fl = load(OUT / "cutoff_floor.json")
    for r in (fl or {}).get("rows", []):
        if r["cutoff_ratio"] == 3.0:
            floor[r["scene"]] = r
    rows = []
    for p in sorted((OUT / "continuum").glob("*.json")):
        c = load(p)
        if not c:
            continue
        name, Bc = c["scene"], c["barrier"]
        cands = []
        for (sw, v), r in _rows(name).items():
            if r.get("error") is not None and r.get("wall_time"):
                cands.append((abs(r["error"]), r["error"], r["wall_time"], r.get("particles"), f"string {sw} {v:g}"))
        for tag, what in (("", "Newton rc 3σ"), ("-rc4", "Newton rc 4σ"), ("-tapered", "Newton tapered")):
            d = load(OUT / "discrete_saddle" / f"{name}{tag}.json")
            for r in (d or {}).get("rows", []):
                if r.get("residual", 0.0) > 1e-4:  # Newton stopped far from the critical point
                    continue
                cands.append((abs(r["error"]), r["error"], r["wall_time"], r["particles"], f"{what} h {r['spacing']:.3g}"))
        rf = load(OUT / "refine" / f"{name}.json")
        if rf and rf.get("error_extrapolated") is not None and not any("[shear]" in w for w in rf.get("warnings", [])):
            cands.append((abs(rf["error_extrapolated"]), rf["error_extrapolated"], rf["wall_time"],
                          rf["levels"][-1]["particles"], "refine " + ", ".join(f"{x['spacing']:.3g}" for x in rf["levels"])))
        best = min(cands) if cands else None
        shipped = _rows(name).get(("resolution", 1.0)) or _rows(name).get(("resolution-explicit", 1.0))
        if shipped is None:  # the stability map ran the shipped scene with default method settings
            for st in (load(q) for q in (OUT / "stability").glob("*.json")):
                if st and st.get("outcome") == "converged" and f'name = "{name}"' in st.get("scene", ""):
                    shipped = dict(barrier=st["barrier"], error=st.get("error"), wall_time=st["wall_time"])
        orders = []
        for tag, ref in (("", floor.get(name, {}).get("limit")), ("-tapered", Bc), ("-rc4", Bc)):
            d = load(OUT / "discrete_saddle" / f"{name}{tag}.json")
            rr = sorted((d or {}).get("rows", []), key=lambda r: -r["spacing"])
            if len(rr) >= 2 and ref is not None:
                e1, e2 = rr[-2]["barrier"] - ref, rr[-1]["barrier"] - ref
                if e1 * e2 > 0:
                    orders.append(f"{math.log(e1 / e2) / math.log(rr[-2]['spacing'] / rr[-1]['spacing']):.2f} "
                                  f"({tag.strip('-') or 'rc 3σ'})")
        fr = floor.get(name)
        rows.append([name, fmt(Bc, "{:.5f}"),
                     (f"{shipped['barrier']:.5f} ({pct(shipped['error'])}, {shipped['wall_time']:.0f} s)" if shipped else "—"),
                     (f"{pct(best[1], 3)}: {best[4]}, N {best[3]}, {best[2]:.0f} s" if best else "—"),
                     ", ".join(orders) or "—",
                     (f"{fr['limit']:.5f} ({pct(fr['offset'], 2)})" if fr else "—"),
                     (f"{pct(rf['error_extrapolated'])} in {rf['wall_time']:.0f} s"
                      + (" (forced; the continuum is unforced)" if any("[shear]" in w for w in rf.get("warnings", [])) else "")
                      if rf and rf.get("error_extrapolated") is not None else "—")])
    md.append(table(["scene", "continuum", "path at spacing 0.5 (error, wall)", "best error reached (how, N, wall)",
                     "observed order", "floor of rc = 3σ", "refine (error, wall)"], rows) if rows else "(not run)")
    md.append("")


def continuum_section(md):
    md.append("## 1. Continuum reference\n")
    md.append("`python -m pyworkflow continuum SCENE.toml -o OUT.json` (`pyworkflow.continuum.solver`): "
              "F[ρ] = ∫ f(ρ) + κ/2 |∇ρ|² on the scene's periodic box, pseudo-spectral (FFT) grid, "
              "mass fixed; droplet minimum by the semi-implicit flow + Newton–Krylov, critical "
              "nucleus by a climbing string + Newton–Krylov, Hessian index by Lanczos with the "
              "constant and translation modes removed.  `barrier` = F_saddle − F_uniform; "
              "`grid error` = |barrier(4 points/width) − barrier(3 points/width)|.\n")
    rows = []
    for p in sorted((OUT / "continuum").glob("*.json")):
        d = load(p)
        if not d:
            continue
        c = d.get("cnt") or {}
        rows.append([d["scene"], "×".join(map(str, d["grid"]["shape"])), fmt(d["barrier"], "{:.6f}"),
                     fmt(d["F_uniform"], "{:.4f}"), fmt(d["F_droplet"], "{:.4f}"), fmt(d["F_saddle"], "{:.4f}"),
                     f"{d['saddle_index']} / {d['droplet_index']}",
                     fmt(d["saddle_eigenvalues"][0], "{:.3f}"), fmt(d["radius_saddle"], "{:.3f}"),
                     fmt(d["radius_droplet"], "{:.3f}"), fmt(c.get("barrier"), "{:.4g}"),
                     fmt(d.get("grid_error"), "{:.1e}"), fmt(d["wall_time_total"], "{:.1f}")])
    if rows:
        md.append(table(["scene", "grid", "barrier", "F_uniform", "F_droplet", "F_saddle",
                         "index saddle / droplet", "λ_neg", "R* (equiv.)", "R_B", "CNT barrier",
                         "grid error", "wall s"], rows))
    else:
        md.append("(not run)")
    md.append("\nSolver accuracy (tests/test_continuum.py, small grids): the gradient of the "
              "discrete F against central differences to 1e-7 (2D and 3D, double well and van der "
              "Waals); exponential convergence in the grid (tiny scene: F_droplet errors 1.1e-4, "
              "2.6e-7, 5.8e-8, 2e-11 at 16, 20, 24, 32 points per 10 lengths; barrier error 8e-9 "
              "already at 16); one negative constrained-Hessian eigenvalue at the saddle, none at "
              "the droplet (Lanczos = dense to 1e-8); flat-slab tension = √(2κA)(ρl−ρv)³/6 to 1e-10 "
              "(double well, ratio 3 and 10) and the registry's ∫√(2κω)dρ to 1e-8 (van der Waals); "
              "the critical nucleus against sharp-interface CNT in the closed box: F*/F*_CNT − 1 = "
              "−0.287, −0.111, −0.084 at R* = 1.55, 2.46, 2.78, i.e. ε R*² = −0.69, −0.67, −0.65: "
              "ε = O(R*⁻²) → 0.  The scenes' nuclei are small (R* = 1.3–2.7 w), so CNT is off by "
              "10–80 % there and only the continuum solution is a reference.\n")


def _rows(name):
    rows = {}
    for p in sorted((OUT / "error_runtime").glob(f"{name}.*json")):
        d = load(p)
        for r in (d or {}).get("rows", []):
            rows[(r["sweep"], r["value"])] = r
    return rows


def _cont(name):
    d = load(OUT / "continuum" / f"{name}.json")
    return None if d is None else d["barrier"]


def error_runtime_section(md, plt):
    from pyworkflow.path import refine as R

    md.append("## 2. Error against run time\n")
    md.append("`analysis/study_error_runtime.py`: the string path (`python -m pyworkflow path`) "
              "over particle resolution (refinement factor r: spacing 0.5/r, σ/spacing, rc/σ and "
              "the quadrature fixed), number of images, string tolerance `path.tol` and endpoint "
              "tolerance `path.relax_tol`; error = (B − B_continuum)/B_continuum.  Wall times are "
              "on this 2-core machine shared with other jobs (the load average at the start of "
              "each run is listed; at load ~4 runs are ~2–3× slower than at load ~1).  "
              "`analysis/study_discrete_saddle.py`: the same barrier from the discrete F_h directly "
              "(Newton–Krylov on μ_k = const started from the continuum nucleus remapped onto the "
              "cells; no string, no endpoint relaxation), which reaches much finer resolutions.\n")
    names = sorted({p.name.split(".")[0] for p in (OUT / "error_runtime").glob("*.json")} |
                   {p.stem for p in (OUT / "discrete_saddle").glob("*.json") if "-" not in p.stem[-8:] or True})
    names = sorted({n.split("-rc")[0].split("-tapered")[0] for n in names})
    for name in names:
        Bc = _cont(name)
        rows = _rows(name)
        ds = load(OUT / "discrete_saddle" / f"{name}.json")
        if not rows and not ds:
            continue
        md.append(f"### {name}\n")
        md.append(f"Continuum barrier {fmt(Bc, '{:.6f}')}.\n")
        if rows:
            t = []
            for (sw, v), r in sorted(rows.items(), key=lambda kv: (kv[0][0], kv[0][1])):
                t.append([sw, fmt(v, "{:g}"), fmt(r.get("spacing"), "{:.4g}"), fmt(r.get("particles")),
                          fmt(r.get("images")), fmt(r.get("tol"), "{:g}"), fmt(r.get("barrier"), "{:.5f}"),
                          pct(r.get("error")), fmt(r.get("iterations")), fmt(r.get("wall_time"), "{:.1f}"),
                          fmt(r.get("load"), "{:.1f}"), r.get("status", "")[:40]])
            md.append(table(["sweep", "value", "spacing", "N", "images", "tol", "barrier", "error",
                             "iterations", "wall s", "load", "status"], t))
            for swn, what in (("resolution", "current code (Anderson string stepper)"),
                              ("resolution-explicit", "explicit string stepper (before the speed issue)")):
                res = sorted([r for (sw, v), r in rows.items() if sw == swn and r.get("barrier") is not None
                              and r.get("converged", True)], key=lambda r: -r["spacing"])
                if len(res) < 2:
                    continue
                h = [r["spacing"] for r in res]
                B = [r["barrier"] for r in res]
                orders = []
                for i in range(len(res) - 1):
                    if Bc is not None:
                        e1, e2 = B[i] - Bc, B[i + 1] - Bc
                        if e1 * e2 > 0:
                            orders.append(math.log(e1 / e2) / math.log(h[i] / h[i + 1]))
                rich = R.richardson(h[-2:], B[-2:])
                md.append(f"\n{what}, converged levels: observed order against the continuum between "
                          f"consecutive spacings {', '.join(f'{x:g}' for x in h)}: "
                          f"{', '.join(f'{o:.2f}' for o in orders) or '—'}; Richardson (order 2) from the "
                          f"two finest: {rich['extrapolated']:.5f} "
                          f"({pct((rich['extrapolated'] - Bc) / Bc) if Bc else '—'}).\n")
        if ds and ds.get("rows"):
            md.append(_discrete_table(name, Bc))
        _wp_figure(name, rows, Bc, plt, md)
    md.append(_floor_text())


def _discrete_table(name, Bc):
    lines = []
    for tag, what in (("", "Gaussian, rc = 3σ (default)"), ("-rc4", "Gaussian, rc = 4σ"),
                      ("-tapered", "tapered, rc = 3σ")):
        d = load(OUT / "discrete_saddle" / f"{name}{tag}.json")
        if not d or not d.get("rows"):
            continue
        rows = sorted(d["rows"], key=lambda r: -r["spacing"])
        t = []
        prev = None
        for r in rows:
            o = "—"
            if prev is not None and Bc is not None:
                e1, e2 = prev["barrier"] - Bc, r["barrier"] - Bc
                if e1 * e2 > 0 and abs(e2) < abs(e1):
                    o = f"{math.log(e1 / e2) / math.log(prev['spacing'] / r['spacing']):.2f}"
            t.append([fmt(r["spacing"], "{:.4g}"), r["particles"], fmt(r["barrier"], "{:.6f}"), pct(r["error"], 3),
                      o, r["evaluations"], fmt(r["wall_time"], "{:.1f}")])
            prev = r
        from pyworkflow.path import refine as R

        h = [r["spacing"] for r in rows]
        B = [r["barrier"] for r in rows]
        lim = R.richardson(h[-2:], B[-2:])["extrapolated"] if len(rows) >= 2 else None
        lines.append(f"\nDiscrete saddle (Newton–Krylov on F_h), kernel {what}; limit by Richardson "
                     f"(order 2) from the two finest: {fmt(lim, '{:.5f}')} "
                     f"({pct((lim - Bc) / Bc, 3) if lim is not None and Bc else '—'} from the continuum):\n")
        lines.append(table(["spacing", "N", "barrier", "error", "order", "LAMMPS evaluations", "wall s"], t))
    return "\n".join(lines) + "\n"


def _floor_text():
    return ("\n**Where the error stops improving, and why.**  With σ/spacing and rc/σ fixed "
            "every discretization error of F_h is O(σ²) = O(h²) (kernel smoothing: κ_eff = κ + "
            "M2 p/ρ², M2 = σ²/2), except one: the pair style differentiates the truncated "
            "Gaussian only inside rc, so ∫ x_a ∂_b W = −δ_ab (1 − ε) with ε = W(rc)|B_rc| = "
            "Q e^(−Q)/(1 − e^(−Q)), Q = (rc/σ)² (the missing delta at the cutoff).  The SPH gradient "
            "g_i is short by ε = 1.11e-3 at rc = 3σ (2.6e-2 at 2σ), so F_h tends to the continuum "
            "functional with κ(1 − ε)², not κ: a floor that does not shrink with h.  The continuum "
            "solver with κ(1 − ε)² gives 1.94466 for the small scene, where the rc = 3σ sequence "
            "extrapolates to 1.9438–1.9444 (−0.29 to −0.32 %); at rc = 4σ (ε = 1.8e-6) the sequence "
            "is second order all the way to the continuum value, and so is the tapered kernel "
            "(`particles.kernel = \"tapered\"`, W, W', W'' zero at rc: no missing delta) at the same "
            "cost as the default: +3.26, +1.51, +0.85, +0.55, +0.38 % at spacing 0.5 … 1/6.  The "
            "floor is −0.25 % (ratio 10), −0.28 % (small scene) in 2D and −1.27 % in 3D (ε = 2.5e-3, "
            "barrier ∝ κ^(3/2)): with the default kernel the 3D barrier cannot get within 1 % of the "
            "continuum as h → 0, only while crossing it.  The remap quadrature (2 points "
            "per spacing) does not enter the discrete saddle at all (F_h depends on the masses "
            "only); along the string it sets the remapped increments (measured 2.3x faster than the "
            "grid computation at the same result, DESIGN §3 (viii)).  The string tolerance adds "
            "+0.04 % (tol 1e-3) to +0.3 % (1e-2) on the small scene; the number of images with the "
            "climbing image below 1e-5.\n")


def _wp_figure(name, rows, Bc, plt, md):
    if plt is None or Bc is None:
        return
    fig, ax = plt.subplots(figsize=(6, 4.2))
    marks = {"resolution": "o-", "resolution-explicit": "o:", "images": "s", "tol": "^", "relax_tol": "v"}
    for sw, mk in marks.items():
        pts = [(r["wall_time"], abs(r["error"]), v) for (s, v), r in sorted(rows.items(), key=lambda kv: kv[0][1])
               if s == sw and r.get("error") is not None and r.get("wall_time")]
        if not pts:
            continue
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], mk, label=f"string: {sw}")
        for t, e, v in pts:
            ax.annotate(f"{v:g}", (t, e), fontsize=7, xytext=(3, 3), textcoords="offset points")
    for tag, mk, lab in (("", "x--", "Newton on F_h, rc 3σ"), ("-rc4", "+--", "Newton on F_h, rc 4σ"),
                         ("-tapered", "d--", "Newton on F_h, tapered")):
        d = load(OUT / "discrete_saddle" / f"{name}{tag}.json")
        if d and d.get("rows"):
            pts = [(r["wall_time"], abs(r["error"])) for r in sorted(d["rows"], key=lambda r: -r["spacing"])]
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], mk, label=lab + " (by spacing)", alpha=0.8)
    rf = load(OUT / "refine" / f"{name}.json")
    if rf and rf.get("error_extrapolated") is not None:
        ax.loglog([rf["wall_time"]], [abs(rf["error_extrapolated"])], "*", ms=12, color="k", label="refine (Richardson)")
    ax.axhline(3e-3, color="gray", lw=0.8, ls=":")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("relative error of the barrier")
    ax.set_title(f"{name}: work–precision (labels: factor / images / tol)", fontsize=9)
    ax.legend(fontsize=7)
    FIG.mkdir(parents=True, exist_ok=True)
    p = FIG / f"work_precision_{name}.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    md.append(f"\n![work-precision {name}]({rel(p)})\n")


def refine_section(md):
    md.append("## 3. Richardson extrapolation: `python -m pyworkflow refine`\n")
    rows = []
    for p in sorted((OUT / "refine").glob("*.json")):
        d = load(p)
        if not d:
            continue
        lv = d["levels"]
        rows.append([d["scene"], ", ".join(f"{x['spacing']:.4g}" for x in lv),
                     ", ".join(f"{x['barrier']:.5f}" for x in lv),
                     ", ".join(pct(x.get("error")) for x in lv),
                     fmt(d["extrapolated"], "{:.5f}") + " ± " + fmt(d["error_estimate"], "{:.2g}"),
                     fmt(d["order"], "{:.2f}") + (" (observed)" if d.get("order_observed") else " (assumed)"),
                     fmt(d.get("continuum", {}).get("barrier"), "{:.5f}"), pct(d.get("error_extrapolated")),
                     fmt(d["wall_time"], "{:.0f}")])
    md.append(table(["scene", "spacings", "barriers", "errors", "extrapolated", "order", "continuum",
                     "error", "wall s"], rows) if rows else "(not run)")
    md.append("")
    md.append("Droplet depth H_B − H_A and reverse barrier H_TS − H_B (the droplet's evaporation) of the "
              "same runs, each extrapolated on its own (its own observed order with three levels or more, "
              "from the three finest), against the continuum F_droplet − F_uniform and F_saddle − "
              "F_droplet; per level the value and (error against the continuum):\n")
    rows = []
    for p in sorted((OUT / "refine").glob("*.json")):
        d = load(p)
        if not d or "droplet_depth" not in d:
            continue
        lv = d["levels"]
        for q, label, key in (("droplet_depth", "depth", "error_droplet_depth"),
                              ("reverse_barrier", "reverse barrier", "error_reverse_barrier")):
            r = d[q]
            rows.append([d["scene"], label,
                         ", ".join(f"{x[q]:.5g} ({pct(x.get(key))})" for x in lv),
                         fmt(r["extrapolated"], "{:.5f}") + " ± " + fmt(r["error_estimate"], "{:.2g}"),
                         fmt(r["order"], "{:.2f}") + (" (observed)" if r.get("order_observed") else " (assumed)"),
                         fmt(r.get("continuum"), "{:.5f}"), pct(r.get("error_extrapolated"), 3)])
    md.append(table(["scene", "quantity", "per level: value (error)", "extrapolated", "order", "continuum",
                     "error"], rows) if rows else "(no stored refine JSON reports the depth yet)")
    warn = [(d["scene"], w) for d in (load(p) for p in sorted((OUT / "refine").glob("*.json"))) if d
            for w in d.get("warnings", [])]
    if warn:
        md.append("\nWarnings of these runs: " + "; ".join(f"{n}: {w}" for n, w in warn) + ".")
    md.append("")


def depth_section(md):
    """The droplet's depth against the discrete surface tension (analysis/study_droplet_depth.py)."""
    md.append("## 8. The droplet's depth and the discrete surface tension\n")
    md.append("`.venv/bin/python analysis/study_droplet_depth.py` (analysis/out/droplet_depth/NAME.json; "
              "minimizations of F_h + penalty at fixed positions, no string).  Per level (spacing h, "
              "σ/h, rc/σ, quadrature and the penalty rule as in `refine`): the discrete tension γ_h of a "
              "flat periodic slab (normal along a lattice axis, 0°, and along the diagonal, 45°; "
              "γ_h = F_slab / interface length, exact for the double well, whose coexisting bulk phases "
              "have f = μ = p = 0 in the discrete model too), the lattice sum c = h^d Σ W (bulk term "
              "(c − 1)∫p(ρ)), and the depth H_B − H_A of the endpoints as the path computes them.  "
              "Prediction of the depth error: P_B Δγ (P_B = 2πR_B, R_B the equimolar radius of the "
              "continuum droplet) + (c − 1)[∫p(ρ_B) − V p(ρ̄)], and with K, the R-independent part "
              "measured by the droplet-size series below; the barrier's the same with the continuum "
              "nucleus (barrier errors from analysis/out/refine/NAME.json).  \"ran away\": the "
              "minimization of the slab went to the mass floor (no minimum of the flat interface at "
              "that penalty); Δγ averages the slabs that converged.\n")
    found = False
    for p in sorted((OUT / "droplet_depth").glob("*.json")):
        d = load(p)
        if not d:
            continue
        found = True
        c = d["continuum"]
        md.append(f"### {d['scene']}\n")
        md.append(f"Continuum: γ = {c['gamma']:.5g}, depth {c['droplet_depth']:.5f}, barrier {c['barrier']:.5f}, "
                  f"reverse barrier {c['reverse_barrier']:.5f}; droplet R_B = {c['R_B']:.4f} (γP_B = "
                  f"{c['gamma'] * c['P_B']:.4g}), nucleus R* = {c['R_saddle']:.4f} (γP* = "
                  f"{c['gamma'] * c['P_saddle']:.4g}).  Wall time {d.get('wall_time', float('nan')):.0f} s "
                  f"(load {d.get('load', float('nan')):.1f}).\n")

        def slab(s):
            if s is None:
                return "—"
            tag = " ran away" if s["ran_away"] else ("" if s["converged"] else " n.c.")
            return f"{pct((s['gamma_h'] - c['gamma']) / c['gamma'])}{tag}"

        rows = []
        for r in d["levels"]:
            rows.append([fmt(r["spacing"], "{:.4g}"), r["particles"], fmt(r["eps"], "{:.4g}"),
                         fmt(r["c_minus_1"], "{:+.2e}"), slab(r.get("slab_0")), slab(r.get("slab_45")),
                         f"{r['depth']:.5f} ({pct(r['rel_error_depth'])})", fmt(r["error_depth"], "{:+.4f}"),
                         fmt(r.get("tension_pred_depth"), "{:+.4f}"), fmt(r["bulk_pred_depth"], "{:+.4f}"),
                         fmt(r.get("K"), "{:+.4f}"), fmt(r.get("pred_depth"), "{:+.4f}") + (
                             f" / {r['pred_depth_K']:+.4f}" if r.get("pred_depth_K") is not None else ""),
                         fmt(r.get("error_barrier"), "{:+.4f}"), fmt(r.get("pred_barrier"), "{:+.4f}") + (
                             f" / {r['pred_barrier_K']:+.4f}" if r.get("pred_barrier_K") is not None else "")])
        md.append(table(["h", "N", "ε", "c − 1", "Δγ/γ 0°", "Δγ/γ 45°", "depth (error)", "Δdepth",
                         "P_B Δγ", "bulk", "K", "predicted (without / with K)", "Δbarrier",
                         "predicted (without / with K)"], rows))
        dr = d.get("depth_richardson")
        if dr:
            md.append(f"\nDepth over h = {', '.join(fmt(r['spacing'], '{:.4g}') for r in d['levels'])} (endpoints "
                      f"only, no string): Richardson (`refine.richardson`) {dr['extrapolated']:.5f} ± "
                      f"{dr['error_estimate']:.2g}, order {dr['order']:.3g} "
                      f"({'observed' if dr.get('order_observed') else 'assumed'}), error "
                      f"{pct(dr['error_extrapolated'], 3)}; local orders of the error against the continuum "
                      + ", ".join(f"{x:.2f}" for x in dr.get("local_orders", [])) + ".")
        if d.get("series"):
            md.append("\nDroplet-size series (same box and level, mean density varied; particle minus "
                      "continuum droplet energy less the bulk term, fitted as Δγ_eff P_B + K over the "
                      "droplets at the level's own penalty; * = the driver raised the penalty, not fitted):\n")
            rows = []
            for sr in d["series"]:
                same = lambda q, e=sr.get("eps"): e is None or abs(q["eps"] - e) <= 1e-12 * e  # noqa: E731
                rows.append([fmt(sr["spacing"], "{:.4g}"),
                             ", ".join(f"{q['R_B']:.2f}" + ("" if same(q) else "*") for q in sr["points"]),
                             ", ".join(f"{q['dF_B'] - q['bulk_B']:+.4f}" for q in sr["points"]),
                             f"{fmt(sr['dgamma_eff'], '{:+.5f}')} ({pct(sr.get('dgamma_eff_rel'))})",
                             fmt(sr.get("dgamma_slab"), "{:+.5f}"), fmt(sr["K"], "{:+.4f}"),
                             fmt(sr["fit_max_residual"], "{:.1e}")])
            md.append(table(["h", "R_B", "ΔF_B − bulk", "Δγ_eff (fit)", "Δγ (slabs)", "K", "fit max residual"], rows))
        md.append("")
    if not found:
        md.append("(not run)\n")


def stability_section(md):
    md.append("## 4. Stiff and extreme cases: stability map\n")
    md.append("`analysis/study_stability.py`: each case run with the default method settings "
              "(no dt, relax_*, tol or patience keys).  'mono' = H rises strictly to the transition "
              "state and falls strictly after it; 'dip' = H_B − min H after the transition state "
              "(0 when the path does not go below its endpoint).\n")
    order = ["base", "w1", "w2", "w4", "w4-dt", "w8", "s0.7", "s0.8", "s0.9", "s1", "s1.5", "s2", "rc2",
             "tapered", "eta30", "eta30-dt", "eta100", "ratio10", "ratio10-pb", "ratio100", "ratio100-pb",
             "shear0.2", "shear0.4", "3d"]
    found = {p.stem: load(p) for p in (OUT / "stability").glob("*.json")}
    cases = [found[k] for k in order if found.get(k)] + [v for k, v in sorted(found.items()) if k not in order and v]
    mf = load(OUT / "mass_filter_cut0.5.json")
    for pth in (mf or {}).get("paths", []):
        if pth.get("scene") == "droplet-2d-ratio10" and "barrier" in pth:
            cases.insert(next((i + 1 for i, c in enumerate(cases) if c["case"] == "ratio10-pb"), len(cases)),
                         dict(case="ratio10 + mass filter (cut 1/2)", outcome="converged" if pth["converged"] else "not converged",
                              barrier=pth["barrier"], continuum=pth["continuum"], error=pth["error"],
                              iterations=pth["iterations"], residual_B=pth["residual_B"], monotone_up=pth["monotone_up"],
                              monotone_down=pth["monotone_down"], dip_below_B=pth["dip_below_B"], p_background=0.0,
                              wall_time=pth["wall_time"], message="analysis/study_mass_filter.py (proposed Flow hook)"))
    rows = []
    for d in cases:
        msg = d.get("message", "")
        if d["outcome"] == "error" and msg.startswith("FloatingPointError"):
            d = dict(d, outcome="blew up (exit 3)")
            msg = msg.split(": ", 1)[1]
        elif d["outcome"] == "blew up":
            d = dict(d, outcome="blew up (exit 3)")
        elif d["outcome"] == "refused":
            d = dict(d, outcome="refused (exit 1)")
        elif d["outcome"] == "not converged":
            d = dict(d, outcome="not converged (exit 2)")
        rows.append([d["case"], d["outcome"], fmt(d.get("barrier"), "{:.4f}"), fmt(d.get("continuum"), "{:.4f}"),
                     pct(d.get("error"), 1), fmt(d.get("iterations")), fmt(d.get("residual_B"), "{:.1e}"),
                     (f"{fmt(d.get('monotone_up'))}/{fmt(d.get('monotone_down'))}" if "monotone_up" in d else "—"),
                     fmt(d.get("dip_below_B"), "{:.3g}"), fmt(d.get("p_background"), "{:.3g}"),
                     fmt(d.get("wall_time"), "{:.0f}"), msg[:140].replace("|", "/")])
    md.append(table(["case", "outcome", "barrier", "continuum", "error", "iterations", "B residual",
                     "mono up/down", "dip", "P0", "wall s", "message"], rows) if rows else "(not run)")
    md.append("")


def drift_section(md, plt):
    md.append("## 5. The ratio-10 droplet: why it drifts, and the remedy\n")
    d = load(OUT / "ratio10_drift.json")
    if not d:
        md.append("(not run)\n")
        return
    fd = d["checks"].get("background_fd")
    if fd:
        md.append(f"Python emulation of the background-pressure term checked against finite "
                  f"differences: μ {fd[0]:.1e}, force {fd[1]:.1e} (relative).\n")
    rows = []
    for r in d["runs"]:
        neg = ", ".join(f"{h['value']:.3g} ({h['smooth']:.2f}, r {h['radius']:.2f})" for h in r["hessian"])
        fe = ", ".join(f"{e['re']:+.3g}" for e in r["flow_eigen"] if "re" in e)
        rows.append([r["scene"], fmt(r["p0"], "{:g}"), r["stop"], f"{r['best_residual_rel']:.1e} @ {r['best_iteration']}",
                     f"{r['final_residual_rel']:.1e}", fmt(r["growth_rate_measured"], "{:.3g}"),
                     neg, fe, str(r["p_negative_band"]), fmt(r["p_min"], "{:.3g}")])
    md.append(table(["scene", "P0", "relaxation stop", "best abs. residual / first", "final", "grid-scale growth rate (1/time)",
                     "lowest Hessian eigenvalues (smoothness, radius)", "rightmost flow eigenvalues (1/time)",
                     "p + P0 < 0 on", "min p + P0"], rows))
    if d.get("paths"):
        t = [[fmt(p.get("p0"), "{:g}"), fmt(p.get("barrier"), "{:.4f}"), fmt(p.get("converged")),
              fmt(p.get("iterations")), fmt(p.get("residual_B"), "{:.1e}"),
              f"{fmt(p.get('monotone_before'))}/{fmt(p.get('monotone_after'))}", fmt(p.get("dip_below_B"), "{:.3g}"),
              fmt(p.get("wall_time"), "{:.0f}"), p.get("error", "")[:100]] for p in d["paths"]]
        md.append("\nPath without the hand-tuned keys:\n")
        md.append(table(["P0", "barrier", "converged", "iterations", "B residual", "mono up/down", "dip below H_B",
                         "wall s", "error"], t))
    mf = [x for x in (load(OUT / "mass_filter.json"), load(OUT / "mass_filter_cut0.5.json")) if x]
    if mf:
        md.append("\n**The remedy: the grid-scale mass-rate filter** (`analysis/study_mass_filter.py`, "
                  "`pyworkflow.fixedpos.filters`; the ratio-10 scene without its hand-tuned dt, relax_dt, "
                  "relax_patience, tol, max_iter).  Relaxation of B (explicit, relax_dt 0.05):\n")
        t = []
        for x in mf:
            for r in x.get("relax", []):
                t.append([fmt(r["cut"], "{:.3g}"), r["stop"], f"{r['best']:.1e} @ {r['best_step']}", f"{r['final']:.1e}",
                          f"{r['record']['grid'][0]:.1e} → {r['record']['grid'][-1]:.1e}", fmt(r["wall_time"], "{:.0f}")])
        md.append(table(["filter cut", "stop", "best ‖b‖/‖b₀‖", "final", "grid-scale amplitude", "wall s"], t))
        t = []
        for x in mf:
            for p in x.get("paths", []):
                if "error" in p and isinstance(p["error"], str):
                    t.append([p["scene"], fmt(p["cut"], "{:.3g}"), p["error"][:60]] + [""] * 7)
                    continue
                t.append([p["scene"], fmt(p["cut"], "{:.3g}"), fmt(p["converged"]), fmt(p["iterations"]),
                          fmt(p["barrier"], "{:.5f}"), pct(p["error"]), fmt(p["residual_B"], "{:.1e}"),
                          f"{fmt(p['monotone_up'])}/{fmt(p['monotone_down'])}", fmt(p["dip_below_B"], "{:.3g}"),
                          fmt(p["wall_time"], "{:.0f}")])
        md.append("\nPaths (filter cut 0 = unfiltered; stability case `ratio10` is the unfiltered ratio-10 path):\n")
        md.append(table(["scene", "cut", "converged", "iterations", "barrier", "error vs continuum", "B residual",
                         "mono up/down", "dip below H_B", "wall s"], t))
        if plt is not None:
            fig, ax = plt.subplots(figsize=(6, 3.8))
            for x in mf:
                for r in x.get("relax", []):
                    b0 = r["record"]["b"][0]
                    ax.semilogy(r["record"]["step"], [v / b0 for v in r["record"]["b"]], label=f"cut {r['cut']:.3g}")
            ax.set_xlabel("relaxation step (dt 0.05)")
            ax.set_ylabel("|b| / |b_0| of endpoint B")
            ax.set_title("droplet-2d-ratio10: mass-rate filter")
            ax.legend(fontsize=8)
            fig.tight_layout()
            FIG.mkdir(parents=True, exist_ok=True)
            pth = FIG / "ratio10_filter.png"
            fig.savefig(pth, dpi=110)
            plt.close(fig)
            md.append(f"\n![ratio-10 filter]({rel(pth)})\n")
    if plt is not None:
        fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
        for r in d["runs"]:
            st = r["record"]["step"]
            b = [x / r["record"]["b"][0] for x in r["record"]["b"]]
            lab = f"{r['scene']} P0={r['p0']:g}"
            axs[0].semilogy(st, b, label=lab)
            axs[1].semilogy(st, [max(a, 1e-16) for a in r["grid_amplitude"]], label=lab)
        axs[0].set_xlabel("relaxation step")
        axs[0].set_ylabel("|b| / |b_0|")
        axs[1].set_xlabel("relaxation step")
        axs[1].set_ylabel("grid-scale mass amplitude (rms)")
        axs[0].legend(fontsize=7)
        fig.tight_layout()
        FIG.mkdir(parents=True, exist_ok=True)
        p = FIG / "ratio10_drift.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        md.append(f"\n![ratio-10 drift]({rel(p)})\n")


def three_d_section(md, plt):
    md.append("## 6. 3D\n")
    name = "droplet-3d-small"
    Bc = _cont(name)
    rows = _rows(name)
    ds = load(OUT / "discrete_saddle" / f"{name}.json")
    if Bc is None:
        md.append("(not run)\n")
        return
    md.append(f"Continuum barrier {Bc:.6f}.\n")
    t = [[fmt(r.get("spacing"), "{:.4g}"), fmt(r.get("particles")), fmt(r.get("barrier"), "{:.5f}"), pct(r.get("error")),
          fmt(r.get("iterations")), fmt(r.get("wall_time"), "{:.0f}")]
         for (sw, v), r in sorted(rows.items()) if sw == "resolution"]
    if t:
        md.append("String path:\n")
        md.append(table(["spacing", "N", "barrier", "error", "iterations", "wall s"], t))
    if ds:
        md.append(_discrete_table(name, Bc))
    from pyworkflow.path import refine as R

    fl = load(OUT / "cutoff_floor.json")
    floor = [r for r in (fl or {}).get("rows", []) if r["scene"] == name and r["cutoff_ratio"] == 3.0]

    def one_percent(tag):
        """From the two finest Newton levels of discrete_saddle/NAME{tag}.json: (rows,
        h1, h2, B2, observed order p, spacing and particle count for 1 %, Richardson
        limit), or None with fewer than two levels."""
        rows_t = sorted((load(OUT / "discrete_saddle" / f"{name}{tag}.json") or {}).get("rows", []),
                        key=lambda r: -r["spacing"])
        if len(rows_t) < 2:
            return None
        (h1, B1), (h2, B2) = [(r["spacing"], r["barrier"]) for r in rows_t[-2:]]
        p = math.log((B1 - Bc) / (B2 - Bc)) / math.log(h1 / h2)
        h_1 = (0.01 / ((B2 - Bc) / Bc / h2**p)) ** (1 / p)
        n_1 = math.prod(load(OUT / "continuum" / f"{name}.json")["box"]) / h_1**3
        return rows_t, h1, h2, B2, p, h_1, n_1, R.extrapolate(h1, h2, B1, B2, 2.0)

    est = one_percent("-rc4")
    if est:
        rows4, h1, h2, B2, p, h_1, n_1, rich = est
        string_s = None
        sh = rows.get(("resolution", 1.0)) or rows.get(("resolution-explicit", 1.0))
        st3 = load(OUT / "stability" / "3d.json")
        if sh:
            string_s = sh["wall_time"]
        elif st3 and st3.get("barrier") is not None:
            string_s = st3["wall_time"]
            md.append(f"\nString path at spacing 0.5 with default method settings (stability case `3d`): "
                      f"barrier {st3['barrier']:.5f} ({pct(st3.get('error'))}), {st3['outcome']}, "
                      f"{st3.get('iterations')} iterations, {st3['wall_time']:.0f} s.\n")
        md.append(f"\n**What 1 % needs.**  With the default kernel (rc = 3σ) the 3D barrier tends to "
                  f"{fmt(floor[0]['limit'], '{:.5f}') if floor else '—'} "
                  f"({pct(floor[0]['offset']) if floor else '—'} from the continuum) as the spacing goes to zero: "
                  f"it is within 1 % of the continuum only in a window of spacings while the +O(h²) error "
                  f"crosses that offset, not in the limit.  With rc = 4σ (or the tapered kernel) the error is "
                  f"{pct((B2 - Bc) / Bc)} at spacing {h2:g}, order {p:.2f} (spacings {h1:g}, {h2:g}), so 1 % needs "
                  f"spacing ≈ {h_1:.3f} (w/{1 / h_1:.1f}), about {n_1:,.0f} particles in this 10³ box; a string run "
                  f"costs ∝ N × iterations ∝ h⁻⁵ (explicit steps ∝ h²): "
                  + (f"{(0.5 / h_1) ** 5:.0f} × the {string_s / 60:.0f}-minute run at spacing 0.5, " if string_s else "")
                  + f"while Richardson over the two coarse levels ({h1:g}, {h2:g}; rc = 4σ) already gives "
                  f"{rich:.5f} ({pct((rich - Bc) / Bc)}) for {sum(r['wall_time'] for r in rows4[-2:]) / 60:.0f} "
                  f"minutes of Newton–Krylov on F_h.\n")
    est = one_percent("-tapered")  # the default kernel of 0.2
    if est:
        rowst, h1, h2, B2, p, h_1, n_1, rich = est
        md.append(f"\n**With the tapered kernel** (the default since version 0.2): {pct((B2 - Bc) / Bc)} at "
                  f"spacing {h2:g}, order {p:.2f} between {h1:g} and {h2:g}, no floor; 1 % needs spacing ≈ "
                  f"{h_1:.3f} (w/{1 / h_1:.1f}), about {n_1:,.0f} particles in this box (a string run ∝ h⁻⁵: "
                  f"{(0.5 / h_1) ** 5:.0f} × the run at spacing 0.5); Richardson over {h1:g}, {h2:g} gives "
                  f"{rich:.5f} ({pct((rich - Bc) / Bc)}) for "
                  f"{sum(r['wall_time'] for r in rowst[-2:]) / 60:.0f} minutes of Newton–Krylov on F_h.\n")
    md.append("")


def dynamics_section(md, plt):
    md.append("## 7. Dynamics: ⟨T⟩ and S(k) against time step and run time\n")
    d = load(OUT / "dynamics_error.json")
    if not d:
        md.append("(not run)\n")
        return
    md.append(d.get("summary", "") + "\n")
    rows = [[fmt(r["dt"], "{:g}"), fmt(r["t_run"], "{:g}"), pct(r.get("T_error"), 2),
             fmt(r.get("S_small"), "{:.4f}"), fmt(r.get("S_small_se"), "{:.4f}"), pct(r.get("S_small_error"), 1),
             fmt(r.get("wall"), "{:.0f}"), r.get("error", "")[:80]] for r in d["rows"]]
    md.append(table(["dt", "run time", "⟨T⟩/kT − 1", "S(k ≤ 1.3)/S_RPA", "s.e.", "change vs reference",
                     "wall s", "status"], rows))
    ok = [r for r in d["rows"] if "S_small" in r]
    if ok:
        ref = min(ok, key=lambda r: (r["dt"], -r["t_run"]))
        z = max(abs(r["S_small"] - ref["S_small"]) / math.hypot(r["S_small_se"], ref["S_small_se"])
                for r in ok if r is not ref) if len(ok) > 1 else 0.0
        runs = sorted((r["t_run"], r["S_small_se"]) for r in ok if r["dt"] == 0.02)
        md.append(f"\n⟨T⟩ is within {100 * max(abs(r['T_error']) for r in ok):.2f} % of kT at every time step "
                  f"(fluctuation–dissipation of the pair noise holds to that accuracy up to dt = "
                  f"{max(r['dt'] for r in ok):g}); S at small k changes by at most {z:.1f} combined standard errors "
                  f"against the reference, i.e. no time-step error is resolved at this statistics; its "
                  f"standard error falls with the run time as "
                  + ", ".join(f"{se:.3f} ({t:g})" for t, se in runs)
                  + " (t^-1/2 would give a factor 2 per 4x in run time).  The cost is ∝ run time / dt.\n")
    md.append("")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "analysis" / "REPORT.md"))
    a = ap.parse_args()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        plt = None
    md = ["# Report: errors, costs and stability of the minimum-action-path computation\n",
          "Generated by `.venv/bin/python analysis/make_report.py` from the studies' outputs in "
          "`analysis/out/` (issue 9).  Units: lj.  Regenerate the inputs with the commands in "
          "each section; this file is overwritten.  The stored outputs were computed with "
          "version 0.1, whose default kernel was the cut Gaussian (rows marked tapered / rc = 4σ "
          "name the other settings); version 0.2 makes the tapered kernel the default, whose "
          "sequences have no cutoff floor (the rows marked tapered).  Version 0.3 changes the "
          "method (chemical-potential force, grid-scale mass penalty, endpoints as minima of "
          "F_h; README \"Grid-scale mass modes\"): section 4 (the stability map) and the "
          "droplet-2d-small sweeps of section 2 and its `refine` row of section 3 were re-run with it; the rest of sections 1-3 "
          "and 5-7 are the earlier measurements (the continuum values do "
          "not depend on the method; the penalty moves the discrete barriers by +0.3 % to "
          "+0.6 % on the shipped scenes).  Version 0.4 takes the pseudo-time step from the "
          "flow's stability limit (path.dt = \"auto\", README \"Automatic step\"): section 4's "
          "cases base, w4, w8, eta30, eta100, ratio10, ratio100, s0.9 and rc2 were re-run with it "
          "(the others are 0.3's, at its default step 0.05).  Version 0.6: section 3 re-run (every "
          "shipped scene but droplet-2d, with the droplet's depth and reverse barrier) and section 8 "
          "(the depth against the discrete surface tension) new.\n"]
    summary_section(md)
    continuum_section(md)
    error_runtime_section(md, plt)
    refine_section(md)
    stability_section(md)
    drift_section(md, plt)
    three_d_section(md, plt)
    dynamics_section(md, plt)
    depth_section(md)
    Path(a.out).write_text("\n".join(md) + "\n")
    print(a.out)


if __name__ == "__main__":
    main()
