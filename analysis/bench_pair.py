#!/usr/bin/env python
"""Benchmark of pair sph/korteweg against LAMMPS's pair sdpd/taitwater/isothermal.

Not a test: it prints timings.  Reference set-up (the issue's): an n x n square
lattice in 2D at spacing 0.5 (box 40 x 40 for n = 80), kernel width sigma = 1.0,
cutoff 3.0 (= 3 sigma) for both styles, the same neighbor settings (skin 0.3,
bin, every 1 delay 0 check yes, newton on), the same positions (the lattice with
a small seeded random displacement), forces only.

Variants, each in a fresh LAMMPS instance:
  korteweg-cons   sph/korteweg, conservative force only
  korteweg-fric   + friction (eta)
  korteweg-full   + friction and noise (temp kT seed N; uniform numbers, the default)
  korteweg-full-bm  the same with `noise gaussian` (Box-Muller, the generator of 0.1)
  sdpd            sdpd/taitwater/isothermal (Tait pressure + friction + noise,
                  Lucy kernel with h = cutoff; atom_style sph)

What is timed (nothing is subtracted):
  * mode "static" (default): pure force evaluation, `run 0` for set-up, then
    `run STEPS pre no post yes` without any fix: positions never move, no
    neighbor-list rebuilds, the force is evaluated every step.
  * mode "nve": small random velocities, `fix nve` (sph/korteweg) or `fix sph`
    (sdpd, which integrates its own rho and vest) plus `fix enforce2d`, so the
    run includes integration, ghost updates and any neighbor rebuilds.
  "pair" is LAMMPS's Pair timer of the run (for sph/korteweg it includes its own
  forward/reverse communications inside compute(): ghost masses, densities,
  coefficients).  "loop" is LAMMPS's Loop time (everything in the run: pair,
  neighbor, comm, modify, output).  Both are wall-clock times, so other jobs on
  the machine inflate them.  "cpu" is the CPU time the process (rank 0) spent in
  the whole run (time.process_time), which other jobs inflate much less; with
  several MPI ranks it includes MPI busy-waiting.  All are per atom-step, in
  microseconds, times the number of MPI ranks (core-microseconds; serial by
  default).  The best of --repeat runs is reported.

Usage:  python analysis/bench_pair.py [--n 80] [--steps 200] [--cutoff 3.0]
        [--mode static|nve] [--repeat 1] [--plugin-dir DIR]
Goals (from the issues): korteweg-full <= 0.3 x sdpd (issue 8), korteweg-cons <= 0.5 x sdpd.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time

import pyworkflow  # noqa: F401  (loads libmpi before liblammps; plugin entry point)
import lammps

VARIANTS = ("korteweg-cons", "korteweg-fric", "korteweg-full", "korteweg-full-bm", "sdpd")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=80, help="lattice points per side (default 80)")
    p.add_argument("--spacing", type=float, default=0.5, help="lattice spacing (default 0.5)")
    p.add_argument("--sigma", type=float, default=1.0, help="sph/korteweg sigma (default 1.0)")
    p.add_argument("--cutoff", type=float, default=3.0,
                   help="cutoff of both styles, absolute length (default 3.0); sdpd h = cutoff")
    p.add_argument("--skin", type=float, default=0.3, help="neighbor skin (default 0.3)")
    p.add_argument("--steps", type=int, default=200, help="timed steps per run (default 200)")
    p.add_argument("--repeat", type=int, default=1, help="timed runs per variant, best kept")
    p.add_argument("--mode", choices=("static", "nve"), default="static")
    p.add_argument("--jitter", type=float, default=0.05,
                   help="random displacement of the lattice, in units of the spacing")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help="comma-separated subset of " + ",".join(VARIANTS))
    p.add_argument("--plugin-dir", default=None,
                   help="load sph/korteweg from the *plugin.so files of this folder instead "
                        "of the installed one (LAMMPS_PLUGIN_PATH is set to it alone)")
    a = p.parse_args(argv)
    bad = [v for v in a.variants.split(",") if v not in VARIANTS]
    if bad:
        p.error(f"unknown variant(s) {bad}; choose from {VARIANTS}")
    return a


def common_setup(a, atom_style):
    L = a.n * a.spacing
    mass = a.spacing**2  # number density 1/spacing^2 -> mass density ~1
    # in lj units the lattice scale is a reduced density: 1/spacing^2 in 2D
    dmax = a.jitter * a.spacing
    return f"""
units lj
dimension 2
atom_style {atom_style}
atom_modify map array
boundary p p p
newton on
region box block 0 {L!r} 0 {L!r} -0.5 0.5 units box
create_box 1 box
lattice sq {1.0 / a.spacing**2!r} origin 0.5 0.5 0.0
create_atoms 1 box
mass 1 {mass!r}
displace_atoms all random {dmax!r} {dmax!r} 0.0 4711 units box
neighbor {a.skin!r} bin
neigh_modify every 1 delay 0 check yes
comm_modify vel yes
timestep 0.005
thermo 0
"""


def korteweg_input(a, variant):
    mass = a.spacing**2
    style = (f"pair_style sph/korteweg sigma {a.sigma!r} kappa 0.1 "
             f"fe doublewell 1.0 0.5 2.0 cutoff {a.cutoff!r}")
    if variant in ("korteweg-fric", "korteweg-full", "korteweg-full-bm"):
        style += " eta 0.1 0.2"
    if variant in ("korteweg-full", "korteweg-full-bm"):
        style += " temp 0.001 seed 1234"
    if variant == "korteweg-full-bm":
        style += " noise gaussian"
    cmds = common_setup(a, "atomic") + f"""
fix sphk_mass all property/atom rmass ghost yes
set group all mass {mass!r}
{style}
pair_coeff * *
velocity all create 0.001 8765 dist gaussian mom yes
"""
    if a.mode == "nve":
        cmds += "fix integ all nve\nfix twod all enforce2d\n"
    return cmds


def sdpd_input(a):
    cmds = common_setup(a, "sph") + f"""
set group all sph/rho 1.0
pair_style sdpd/taitwater/isothermal 0.001 0.1 1234
pair_coeff * * 1.0 1.0 {a.cutoff!r}
velocity all create 0.001 8765 dist gaussian mom yes
"""
    if a.mode == "nve":
        cmds += "fix integ all sph\nfix twod all enforce2d\n"
    return cmds


LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
PAIR_RE = re.compile(r"^Pair\s*\|\s*([0-9.eE+-]+)\s*\|\s*([0-9.eE+-]+)\s*\|", re.M)
NEIGH_RE = re.compile(r"Ave neighs/atom = ([0-9.eE+-]+)")


def run_variant(a, variant, logdir):
    log = os.path.join(logdir, variant.replace("/", "_") + ".log")
    lmp = lammps.lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
    try:
        lmp.commands_string(sdpd_input(a) if variant == "sdpd" else korteweg_input(a, variant))
        lmp.command("run 0 post no")
        natoms = lmp.get_natoms()
        cpu = []
        for _ in range(a.repeat):
            t0 = time.process_time()
            lmp.command(f"run {a.steps} pre no post yes")
            cpu.append(time.process_time() - t0)
        me = lmp.extract_setting("world_rank")
        lmp.command("log none")  # flush and close the log file
    finally:
        lmp.close()
    if me != 0:
        return None
    text = open(log).read()
    # the runs are the blocks after the set-up run 0; each has one Loop and one Pair line
    loops = LOOP_RE.findall(text)
    pairs = PAIR_RE.findall(text)
    neighs = NEIGH_RE.findall(text)
    loops, pairs = loops[-a.repeat:], pairs[-a.repeat:]
    nprocs = int(loops[0][1])
    norm = 1e6 * nprocs / (natoms * a.steps)
    return {
        "pair": min(float(p[1]) for p in pairs) * norm,  # avg over ranks, best run
        "loop": min(float(lp[0]) for lp in loops) * norm,
        "cpu": min(cpu) * norm,
        "nprocs": nprocs,
        "natoms": natoms,
        "neighs": float(neighs[-1]) if neighs else float("nan"),
    }


def main(argv=None):
    a = parse_args(argv)
    if a.plugin_dir is not None:
        # importing lammps put the installed plugin folder in LAMMPS_PLUGIN_PATH;
        # LAMMPS reads it when an instance starts, so replace it now
        os.environ["LAMMPS_PLUGIN_PATH"] = os.path.abspath(a.plugin_dir)
    variants = a.variants.split(",")
    res = {}
    with tempfile.TemporaryDirectory(prefix="bench_pair_") as d:
        for v in variants:
            r = run_variant(a, v, d)
            if r is not None:
                res[v] = r
    if not res:
        return 0  # not rank 0
    r0 = next(iter(res.values()))
    print(f"# {r0['natoms']} atoms ({a.n}x{a.n} square lattice, spacing {a.spacing}, 2D), "
          f"sigma {a.sigma}, cutoff {a.cutoff}, skin {a.skin}, newton on, mode {a.mode}, "
          f"{a.steps} steps, best of {a.repeat}, {r0['nprocs']} MPI rank(s)")
    print("# us/atom-step = time x ranks / (atoms x steps); pair = LAMMPS Pair timer, "
          "loop = whole run (Loop time), cpu = process CPU time of the whole run")
    ref = res.get("sdpd")
    cols = ("pair", "loop", "cpu")
    hdr = f"{'variant':<17} {'neigh/atom':>10} " + " ".join(f"{c + ' us':>8}" for c in cols)
    if ref:
        hdr += " " + " ".join(f"{c + '/sdpd':>9}" for c in cols)
    print(hdr)
    print("-" * len(hdr))
    for v, r in res.items():
        line = f"{v:<17} {r['neighs']:10.1f} " + " ".join(f"{r[c]:8.3f}" for c in cols)
        if ref:
            line += " " + " ".join(f"{r[c] / ref[c]:9.3f}" for c in cols)
        print(line)
    if ref:
        for c in ("pair", "cpu"):
            goals = []
            if "korteweg-full" in res:
                x = res["korteweg-full"][c] / ref[c]
                goals.append(f"full {x:.2f}x sdpd (goal <= 0.3: "
                             f"{'met' if x <= 0.3 else 'NOT met'})")
            if "korteweg-cons" in res:
                x = res["korteweg-cons"][c] / ref[c]
                goals.append(f"conservative {x:.2f}x sdpd (goal <= 0.5: "
                             f"{'met' if x <= 0.5 else 'NOT met'})")
            if goals:
                print(f"# goals ({c}): " + "; ".join(goals))
    if "korteweg-full" in res and "korteweg-full-bm" in res and "korteweg-fric" in res:
        f, b, n = (res[k]["pair"] for k in ("korteweg-full", "korteweg-full-bm", "korteweg-fric"))
        print(f"# noise (pair time above friction only): Box-Muller {b - n:.3f} us, uniform "
              f"{f - n:.3f} us per atom-step ({(b - n) / max(f - n, 1e-12):.2f}x cheaper); whole "
              f"style with noise {b / f:.2f}x faster")
    return 0


if __name__ == "__main__":
    sys.exit(main())
