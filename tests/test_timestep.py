"""The automatic pseudo-time step (path.dt = "auto", pyworkflow.fixedpos.timestep) against what
it claims: the explicit flow is stable below the limit it reports and unstable above.

* fast modes: explicit steps of the linearized flow, x_{n+1} = x_n + dt J x_n (J v by
  finite differences of the real LAMMPS rates, as the estimate itself, but iterated
  here, not an eigenvalue solver): at 1.25 x the reported fast limit a random start
  grows by > 10x in 80 steps (measured 3e12; 6e4 at 1.1 x), at 0.8 x it does not grow
  (measured 0.52; 0.51 at 0.95 x): the limit is right to better than 10 %.  A wrong
  factor 2 in 2 / |lambda| (planted: caught) or a limit from a slower mode fails one
  side;
* sound waves: the closed form nu_L / c^2 = 2 eta / (rho^2 f'') written out for the
  shear scene (eta = 1, rho_l = 3, f''(rho_l) = 2 A (rho_l - rho_v)^2 = 4: 1/18);
* the driver: a scene without path.dt runs with the step it says, stores it in the
  path file, and --resume takes it from there (test_path.py resumes the main scene,
  which has no path.dt, bit for bit).
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.path import driver, endpoints
from pyworkflow.io import pathfile
from pyworkflow.fixedpos import timestep
from pyworkflow.config import scene as S

from conftest import TINY_SCENE

NO_DT = TINY_SCENE.replace("dt = 0.1\n", "")


@pytest.fixture(scope="module")
def tiny():
    sc = S.parse(NO_DT)
    assert sc.path.dt == "auto"
    su = driver.setup(sc)
    yield sc, su
    su.close()


def test_wave_limit_closed_form():
    sc = S.load(driver.__file__.replace("pyworkflow/path/driver.py", "inputs/scenes/shear-2d.toml"))
    fl = sc.fluid
    assert fl.eta == (1.0, 1.0) and fl.rho_l == 3.0 and fl.rho_v == 1.0 and fl.A == 0.5
    expected = 2 * 1.0 / (3.0**2 * (2 * 0.5 * (3.0 - 1.0) ** 2))  # vapor: 2/(1 * 4) = 0.5
    assert timestep.wave_limit(fl) == pytest.approx(expected, rel=1e-12)


def _linear_growth(su, m0, P0, dt, steps, seed=0):
    """|x_n| / |x_0| of x_{n+1} = x_n + dt J x_n from a random x_0 (J by forward
    finite differences of the downhill rate of the image (m0, P0))."""
    fl = su.flow
    n, d = P0.shape

    def rate(x):
        m, P = x[:n][None], x[n:].reshape(1, n, d)
        bm, bP = fl.rates(m, P, fl.forces(m, P), [1.0])
        return np.concatenate([bm.ravel(), bP.ravel()])

    x0 = np.concatenate([m0, P0.ravel()])
    b0 = rate(x0)
    v = np.random.default_rng(seed).standard_normal(x0.size)
    v /= np.linalg.norm(v)
    e = 1e-7 * np.linalg.norm(x0)
    growth = 1.0
    for _ in range(steps):  # renormalized each step: the perturbation stays linear
        v = v + dt * (rate(x0 + e * v) - b0) / e
        nv = np.linalg.norm(v)
        growth *= nv
        v /= nv
    return growth


def test_fast_limit_separates_stable_from_unstable_steps(tiny):
    sc, su = tiny
    _, B = endpoints.for_scene(sc)
    m0, P0 = B.initial(sc, su.geometry)
    lim = timestep.stable_dt(su.flow, sc.fluid, m0, P0)
    assert lim.kind == "fast modes" and lim.fast < lim.wave
    assert lim.dt == pytest.approx(timestep.SAFETY * lim.fast)
    assert lim.dt <= timestep.SAFETY_WAVE * lim.wave
    assert lim.evaluations < 80
    above = _linear_growth(su, m0, P0, 1.25 * lim.fast, 80)
    below = _linear_growth(su, m0, P0, 0.8 * lim.fast, 80)
    assert above > 10.0, above
    assert below < 1.0, below


def test_driver_says_stores_and_resumes_the_auto_step(tiny, tmp_path, capsys):
    sc, su = tiny
    out = tmp_path / "p.h5"
    st = driver.run_path(sc, str(out), quiet=True, max_iter=15, su=su)
    said = capsys.readouterr().err
    dt = su.dt_limit.dt
    assert f"path.dt = {dt:.4g} (auto" in said
    assert st.dt == pytest.approx(dt, rel=1e-15)
    assert pathfile.read(str(out)).dt == pytest.approx(dt, rel=1e-15)
    # resume: the stored step, not a new estimate (a fresh set-up has no estimate yet)
    su2 = driver.setup(sc)
    try:
        st2 = driver.run_path(sc, str(out), resume=True, quiet=True, max_iter=20, su=su2)
        assert su2.dt_limit is None
        assert st2.dt == st.dt
    finally:
        su2.close()
