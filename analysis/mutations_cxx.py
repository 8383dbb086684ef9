"""Mutation check of the C++ plugin (not in CI): plant each deliberate bug below, one at a
time, in the working tree's lammps_plugin/ sources, rebuild and reinstall the plugin
(`make install`), run its mapped tests, and restore the source (and the build) after.

    .venv/bin/python analysis/mutations_cxx.py [ID ...]

It edits the checkout in place (the compiled plugin is the installed one), so run it
alone, with no other test run using the plugin; the originals are written back even
when a build or test fails, and the plugin is rebuilt from them at the end.  Prints
one line per bug: caught / SURVIVED / BUILD FAILED; exit 1 if one survived.
Python-file bugs are in analysis/mutations.toml (analysis/mutations.py).
"""

import pathlib
import subprocess
import sys

root = pathlib.Path(__file__).resolve().parents[1]
M = [
 ("kernel-g1-cancelling", "lammps_plugin/sph_models.h",
  "const double r2 = wv + ceQ * (0.5 * x * x);", "const double r2 = (wv + ceQ * (1.0 + x + 0.5 * x * x)) - ceQ * (1.0 + x);",
  ["tests/test_kernel_cutoff.py"]),
 ("kernel-w-difference", "lammps_plugin/sph_models.h",
  "return x > 0.0 ? ceQ * remainder3(x) : 0.0;", "return x > 0.0 ? c * (std::exp(-rsq * inv_s2) - eQ * (1.0 + x + 0.5 * x * x)) : 0.0;",
  ["tests/test_kernel_cutoff.py"]),
 ("hybrid-none-ignored", "lammps_plugin/pair_sph_korteweg.cpp",
  "if (use && !use[type[j]]) continue;", "",
  ["tests/test_lammps_conventions.py::test_pair_coeff_none_separates_the_types"]),
 ("virial-x-fy", "lammps_plugin/pair_sph_korteweg.cpp",
  "const double v3 = dy * fx, v4 = dz * fx, v5 = dz * fy;", "const double v3 = dx * fy, v4 = dx * fz, v5 = dy * fz;",
  ["tests/test_lammps_conventions.py::test_nemd_viscosity_matches_the_shear_wave"]),
 ("respa-silent", "lammps_plugin/fix_shear_forcing.cpp",
  "if (update->whichflag == 1 && update->integrate_style &&", "if (false && update->integrate_style &&",
  ["tests/test_lammps_conventions.py::test_shear_forcing_refuses_respa"]),
 ("temp-as-energy", "lammps_plugin/pair_sph_korteweg.cpp",
  "if (temp_T >= 0.0) kT = force->boltz * temp_T;", "if (temp_T >= 0.0) kT = temp_T;",
  ["tests/test_lammps_conventions.py::test_temp_is_a_temperature_times_boltzmann"]),
 ("noise-epoch-off", "lammps_plugin/pair_sph_korteweg.cpp",
  "    noise_epoch++;\n", "",
  ["tests/test_lammps_conventions.py::test_reset_timestep_draws_fresh_noise"]),
 # walls (tests/test_wall_model.py)
 ("wall-friction-off", "lammps_plugin/pair_sph_korteweg.cpp",
  ": mi * mj * cu / (rhoi * rho[j]) * (si ? eta_at[j] : etai);", ": 0.0;",
  ["tests/test_wall_model.py::test_wall_friction_is_no_slip_and_conserves_momentum"]),
 ("wall-friction-mean-eta", "lammps_plugin/pair_sph_korteweg.cpp",
  ": mi * mj * cu / (rhoi * rho[j]) * (si ? eta_at[j] : etai);", ": mi * mj * cu / (rhoi * rho[j]) * 0.5 * (etai + eta_at[j]);",
  ["tests/test_wall_model.py::test_wall_friction_is_no_slip_and_conserves_momentum"]),
 ("wall-wetting-sign", "lammps_plugin/pair_sph_korteweg.cpp",
  "const double emm = epsij * mi * mj;", "const double emm = -epsij * mi * mj;",
  ["tests/test_wall_model.py::test_wall_energy_matches_numpy"]),
 ("wall-wetting-force-sign", "lammps_plugin/pair_sph_korteweg.cpp",
  "cr += cu * emm;", "cr -= cu * emm;",
  ["tests/test_wall_model.py::test_wall_forces_are_minus_gradient_of_energy"]),
 ("wall-solid-not-in-density", "lammps_plugin/pair_sph_korteweg.cpp",
  "      if (!si || sj) {\n", "      if (!sj) {\n",
  ["tests/test_wall_model.py::test_wall_energy_matches_numpy"]),
 ("wall-solid-gets-fluid-mass", "lammps_plugin/pair_sph_korteweg.cpp",
  "if ((newton || j < nlocal) && (!sj || si)) {", "if (newton || j < nlocal) {",
  ["tests/test_wall_model.py::test_wall_friction_is_no_slip_and_conserves_momentum"]),
 ("wall-stabilize-pair-kept", "lammps_plugin/pair_sph_korteweg.cpp",
  "cr -= cu * (ci * mj + cj * mi);", "",
  ["tests/test_wall_model.py::test_wall_forces_are_minus_gradient_of_energy"]),
 ("mirror-not-in-penalty", "lammps_plugin/pair_sph_korteweg.cpp",
  "if (si == 1 || sj == 1 || (si && sj)) continue;", "if (si || sj) continue;",
  ["tests/test_wall_mirror.py::test_neutral_mirror_wall_is_half_the_doubled_periodic_box"]),
 ("wall-stabilize-psi-in-D", "lammps_plugin/pair_sph_korteweg.cpp",
  "wall_flag ? m * n - (r - psiw[i]) : m * n - r;", "m * n - r;",
  ["tests/test_wall_model.py::test_stabilize_with_a_wall_matches_numpy"]),
]
only = sys.argv[1:]
res = []
for mid, f, find, rep, tests in M:
    if only and mid not in only: continue
    p = root / f
    orig = p.read_text()
    assert orig.count(find) == 1, (mid, orig.count(find))
    p.write_text(orig.replace(find, rep))
    try:
        b = subprocess.run("make install", shell=True, cwd=root, capture_output=True, text=True)
        if b.returncode:
            res.append((mid, "BUILD FAILED", b.stderr[-500:])); continue
        t = subprocess.run([str(root/'.venv/bin/pytest'), '-q', '-x', *tests], cwd=root, capture_output=True, text=True)
        last = [l for l in t.stdout.splitlines() if 'passed' in l or 'failed' in l][-1:]
        res.append((mid, "caught" if t.returncode else "SURVIVED", last))
    finally:
        p.write_text(orig)
    print(res[-1], flush=True)
subprocess.run("make install", shell=True, cwd=root, capture_output=True)
print("sources restored, plugin rebuilt")
sys.exit(1 if any(r[1] != "caught" for r in res) else 0)
