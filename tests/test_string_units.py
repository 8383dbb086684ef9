"""The pieces of the string method (pyworkflow.path.pathstring) as units, against references
written here: the metric, reparametrization to equal arc length (linear and cubic),
mass conservation, the climbing image kept in place, the upwind and centred tangents;
then every method option of [path] run to convergence on the tiny scene of conftest.py.

Synthetic strings live in the space of one image (masses (N,), momenta (N, 2)) of a
6 x 6 lattice; their geometry is built from vectors that are orthonormal in the metric
<a, b> = sum_j (a_m,j b_m,j + lambda a_P,j . b_P,j) / |V_j| by construction (a mass
direction and a momentum direction are orthogonal; each is normalized with the cell
volumes), so arc lengths and angles are known in closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.path import driver, saddle
from pyworkflow.fixedpos.flow import Flow
from pyworkflow.physics.kernel import Kernel
from pyworkflow.physics.lattice import square_lattice
from pyworkflow.fixedpos.remap import Geometry
from pyworkflow.config.scene import PathSettings
from pyworkflow.path.pathstring import PathString

from conftest import tiny_scene

LAM = 0.3


@pytest.fixture(scope="module")
def flow():
    box = (6.0, 6.0)
    g = Geometry(square_lattice(box, 0.5), box, Kernel(2, 0.6, 1.8), 0.5, 2)
    return Flow(g, None, LAM)


def metric(flow, am, aP, bm, bP):
    """The inner product of the flow written out (one image)."""
    V = flow.g.volume
    return float(np.sum(am * bm / V) + LAM * np.sum(np.sum(aP * bP, axis=1) / V))


def directions(flow, seed=0):
    """A mass direction u (sum u = 0) and a momentum direction w, each of unit length in
    the metric (so orthonormal), and a base image (m0, 0)."""
    rng = np.random.default_rng(seed)
    n, V = flow.g.n, flow.g.volume
    u = rng.normal(0, 1, n)
    u -= u.mean()
    u /= np.sqrt(np.sum(u * u / V))
    w = rng.normal(0, 1, (n, 2))
    w /= np.sqrt(LAM * np.sum(np.sum(w * w, axis=1) / V))
    m0 = 1.3 * V
    return m0, u, w


def string_of(flow, M, P, reparam="linear", tangent="upwind"):
    s = PathSettings(images=len(M), reparam=reparam, tangent=tangent)
    return PathString(flow, M, P, s, 0.0, 0.0)


def test_metric_is_the_cell_weighted_inner_product(flow):
    """Flow.inner of 3 pairs of random increments against the formula written out
    (1e-13), and the constructed directions are orthonormal in it."""
    rng = np.random.default_rng(4)
    n = flow.g.n
    am, bm = rng.normal(0, 1, (3, n)), rng.normal(0, 1, (3, n))
    aP, bP = rng.normal(0, 1, (3, n, 2)), rng.normal(0, 1, (3, n, 2))
    got = flow.inner(am, aP, bm, bP)
    for k in range(3):
        assert got[k] == pytest.approx(metric(flow, am[k], aP[k], bm[k], bP[k]), rel=1e-13)
    _, u, w = directions(flow)
    z, zP = np.zeros(n), np.zeros((n, 2))
    assert metric(flow, u, zP, u, zP) == pytest.approx(1.0, rel=1e-13)
    assert metric(flow, z, w, z, w) == pytest.approx(1.0, rel=1e-13)
    assert flow.norm(u[None], zP[None])[0] == pytest.approx(1.0, rel=1e-13)
    assert flow.norm(z[None], w[None])[0] == pytest.approx(1.0, rel=1e-13)


def straight(flow, t):
    """Images at parameters t along the segment from (m0, 0) to (m0 + 2u, 3w): length
    sqrt(13) in the metric."""
    m0, u, w = directions(flow)
    M = m0[None] + 2.0 * t[:, None] * u[None]
    P = 3.0 * t[:, None, None] * w[None]
    return M, P


@pytest.mark.parametrize("reparam", ["linear", "cubic"])
def test_reparametrization_of_a_straight_string_is_exact(flow, reparam):
    """Images at uneven parameters on a straight segment (mass and momentum both
    changing) go to the equally spaced parameters k/(K-1) exactly (1e-12 of the
    length): the arc length of the metric is proportional to t, and linear and cubic
    (not-a-knot) interpolation both reproduce a linear function.  The arc length
    computed by the string equals the segment's, sqrt(13), and the total mass of every
    image stays that of the endpoints (1e-14 relative)."""
    t = np.array([0.0, 0.05, 0.1, 0.4, 0.45, 0.9, 1.0])
    M, P = straight(flow, t)
    st = string_of(flow, M, P, reparam)
    assert st.arclength()[-1] == pytest.approx(np.sqrt(13.0), rel=1e-13)
    st.reparametrize()
    Me, Pe = straight(flow, np.linspace(0, 1, len(t)))
    assert np.abs(st.M - Me).max() < 1e-12 * np.abs(Me).max()
    assert np.abs(st.P - Pe).max() < 1e-12 * np.abs(Pe).max()
    seg = np.diff(st.arclength())
    assert np.allclose(seg, np.sqrt(13.0) / (len(t) - 1), rtol=1e-12)
    assert np.allclose(st.M.sum(axis=1), M[0].sum(), rtol=1e-14)


def arc(flow, theta, R=1.0):
    """Images on a quarter circle of radius R in the (mass u, momentum w) plane."""
    m0, u, w = directions(flow)
    M = m0[None] + R * np.cos(theta)[:, None] * u[None]
    P = R * np.sin(theta)[:, None, None] * w[None]
    return M, P


THETA = np.array([0.0, 0.1, 0.25, 0.7, 0.8, 1.2, np.pi / 2])


def test_linear_reparametrization_places_images_at_equal_arc_length_of_the_polygon(flow):
    """On a circle with uneven angles the linear reparametrization puts image k at arc
    length k S/(K-1) of the polygon through the old images (S = sum of the chords
    2 R sin(dtheta/2)): computed here from the chords, positions equal to 1e-12.
    Total masses are kept (1e-14)."""
    M, P = arc(flow, THETA)
    st = string_of(flow, M, P, "linear")
    chords = 2 * np.sin(np.diff(THETA) / 2)
    s = np.concatenate([[0], np.cumsum(chords)])
    assert np.allclose(st.arclength(), s, rtol=1e-13)
    st.reparametrize()
    K = len(THETA)
    for k in range(1, K - 1):
        target = k * s[-1] / (K - 1)
        j = int(np.searchsorted(s, target) - 1)
        f = (target - s[j]) / chords[j]
        Mref = (1 - f) * M[j] + f * M[j + 1]
        Pref = (1 - f) * P[j] + f * P[j + 1]
        assert np.abs(st.M[k] - Mref).max() < 1e-12 * np.abs(M).max()
        assert np.abs(st.P[k] - Pref).max() < 1e-12 * np.abs(P).max()
    assert np.allclose(st.M.sum(axis=1), M[0].sum(), rtol=1e-14)


def test_cubic_reparametrization_follows_the_circle(flow):
    """The cubic reparametrization of 9 images at uneven angles on a quarter circle puts
    them back on the circle at nearly equal angles: angle errors below 4e-3 rad and
    radii within 1.5e-3 (measured 1.3e-3 and 3.5e-4: the interpolation error of a
    spline through chords of up to 0.45 rad), where the linear one cuts the corners
    (radius error 2.3e-2, of the order of 1 - cos(0.225) = 2.5e-2 at mid-chord;
    asserted > 5e-3, so the two differ).  Total masses are kept to 1e-14 (the spline of the image totals is the
    spline of constant data)."""
    theta = np.array([0.0, 0.05, 0.2, 0.3, 0.75, 0.9, 1.1, 1.3, np.pi / 2])
    _, u, w = directions(flow)
    K = len(theta)
    res = {}
    for kind in ("cubic", "linear"):
        M, P = arc(flow, theta)
        m0 = M[0] - u  # centre of the circle
        st = string_of(flow, M, P, kind)
        st.reparametrize()
        x = np.array([metric(flow, st.M[k] - m0, 0 * P[k], u, 0 * P[k]) for k in range(K)])
        y = np.array([metric(flow, 0 * M[k], st.P[k], 0 * M[k], w) for k in range(K)])
        res[kind] = (np.abs(np.arctan2(y, x) - np.linspace(0, np.pi / 2, K)).max(),
                     np.abs(np.hypot(x, y) - 1).max())
        assert np.allclose(st.M.sum(axis=1), M[0].sum(), rtol=1e-14)
    assert res["cubic"][0] < 4e-3 and res["cubic"][1] < 1.5e-3, res
    assert res["linear"][1] > 5e-3, res


@pytest.mark.parametrize("reparam", ["linear", "cubic"])
def test_reparametrization_keeps_the_climbing_image_and_conserves_mass(flow, reparam):
    """reparametrize(fixed=k) leaves image k bitwise in place and reparametrizes each
    side of it to equal arc length separately: on a straight string with uneven
    parameters, images 1..k-1 go to t = t_k i/k and the others to
    t_k + (1 - t_k)(i - k)/(K-1-k) (1e-12).  Random masses with a common total keep it
    (1e-14) with both interpolations."""
    t = np.array([0.0, 0.02, 0.1, 0.3, 0.35, 0.5, 0.8, 0.85, 1.0])
    K, k = len(t), 5
    M, P = straight(flow, t)
    st = string_of(flow, M, P, reparam)
    st.reparametrize(fixed=k)
    assert np.array_equal(st.M[k], M[k]) and np.array_equal(st.P[k], P[k])
    tk = t[k]
    want = np.concatenate([tk * np.arange(k + 1) / k, tk + (1 - tk) * np.arange(1, K - k) / (K - 1 - k)])
    Me, Pe = straight(flow, want)
    assert np.abs(st.M - Me).max() < 1e-12 * np.abs(Me).max()
    assert np.abs(st.P - Pe).max() < 1e-12 * np.abs(Pe).max()
    # mass conservation of arbitrary strings
    rng = np.random.default_rng(9)
    n = flow.g.n
    Mr = rng.uniform(0.2, 0.5, (K, n))
    Mr *= (Mr[0].sum() / Mr.sum(axis=1))[:, None]
    Pr = rng.normal(0, 0.1, (K, n, 2))
    sr = string_of(flow, Mr, Pr, reparam)
    sr.reparametrize()
    assert np.allclose(sr.M.sum(axis=1), Mr[0].sum(), rtol=1e-14, atol=0)
    sr.reparametrize(fixed=3)
    assert np.allclose(sr.M.sum(axis=1), Mr[0].sum(), rtol=1e-14, atol=0)


def test_tangents_upwind_and_centered(flow):
    """For 6 images along random directions: the upwind tangent at an interior image is
    the unit difference toward the neighbour of higher H where H is monotone there, and
    at a maximum or minimum of H the two differences weighted by max/min of
    |H_{k+1} - H_k|, |H_{k-1} - H_k| (Henkelman-Jonsson, the larger weight on the
    side of the higher neighbour); centered is X_{k+1} - X_{k-1}.  Unit length in the
    metric; all to 1e-12."""
    rng = np.random.default_rng(3)
    n = flow.g.n
    K = 6
    M = 0.4 + 0.05 * rng.normal(0, 1, (K, n))
    P = 0.05 * rng.normal(0, 1, (K, n, 2))
    H = np.array([0.0, 1.0, 3.0, 2.5, 0.5, 1.0])  # up, maximum, down, minimum
    fwd = [(M[k + 1] - M[k], P[k + 1] - P[k]) for k in range(K - 1)]

    def unit(am, aP):
        s = np.sqrt(metric(flow, am, aP, am, aP))
        return am / s, aP / s

    def hj(k):
        a, b = abs(H[k + 1] - H[k]), abs(H[k - 1] - H[k])
        wf, wb = (max(a, b), min(a, b)) if H[k + 1] > H[k - 1] else (min(a, b), max(a, b))
        return unit(wf * fwd[k][0] + wb * fwd[k - 1][0], wf * fwd[k][1] + wb * fwd[k - 1][1])

    want = {1: unit(*fwd[1]),  # H rising: toward k+1
            2: hj(2),  # maximum
            3: unit(*fwd[2]),  # falling: toward k-1, X_k - X_{k-1}
            4: hj(4)}  # minimum
    tm, tP = string_of(flow, M, P, tangent="upwind").tangents(H)
    for k, (wm, wP) in want.items():
        assert np.abs(tm[k - 1] - wm).max() < 1e-12 * np.abs(wm).max(), k
        assert np.abs(tP[k - 1] - wP).max() < 1e-12 * np.abs(wP).max(), k
    cm, cP = string_of(flow, M, P, tangent="centered").tangents(H)
    for k in range(1, K - 1):
        wm, wP = unit(M[k + 1] - M[k - 1], P[k + 1] - P[k - 1])
        assert np.abs(cm[k - 1] - wm).max() < 1e-12 * np.abs(wm).max(), k
        assert np.abs(cP[k - 1] - wP).max() < 1e-12 * np.abs(wP).max(), k


# -- every option of [path], run to convergence ------------------------------------------
# (method, tangent, reparam, climb).  Measured on the tiny scene: the climbing runs
# converge in 215-222 iterations with barriers 0.417296 .. 0.417327, the projected
# string without climbing in 117 iterations (barrier 0.40963).  Not in the list, since
# they do not converge there (a finding, see the closing note of issue 12): the
# simplified method with the centred tangent or the cubic reparametrization keeps a
# normal residual of 1e-2 .. 2e-2 (the full force minus what the reparametrization
# removes is not normal to those tangents), above climb_below, so the climbing image
# never starts; without climbing the simplified string stalls at 2e-3.
OPTIONS = [
    ("simplified", "upwind", "linear", True),
    ("projected", "upwind", "linear", True),
    ("projected", "centered", "linear", True),
    ("projected", "upwind", "cubic", True),
    ("projected", "centered", "cubic", True),
    ("projected", "upwind", "linear", False),
]


def inflow(st, x, box):
    """Smallest, over the interior images but the saddle, fraction of sum_j |P_j . r^_j|
    that points toward the box centre (the droplet's)."""
    dx = x - 0.5 * np.asarray(box)
    er = dx / np.maximum(np.linalg.norm(dx, axis=1), 1e-12)[:, None]
    out = 1.0
    for k in range(1, len(st.mass) - 1):
        if k == st.saddle_index:
            continue
        pr = np.sum(st.momentum[k] * er, axis=1)
        out = min(out, float(np.sum(-pr[pr < 0]) / np.sum(np.abs(pr))))
    return out


@pytest.fixture(scope="module")
def tiny_setup():
    su = driver.setup(tiny_scene())
    yield su
    su.close()


@pytest.mark.parametrize("method, tangent, reparam, climb", OPTIONS,
                         ids=["-".join(map(str, o)) for o in OPTIONS])
def test_every_option_converges_on_the_tiny_scene(tiny_setup, tmp_path, method, tangent, reparam, climb):
    """Each option set runs to convergence (relative residual < tol = 1e-3 within
    max_iter = 2500; measured 35-113 iterations with the upwind tangent, 634 and 1,651
    with the centered one, whose slow tail DESIGN.md §3 (i) describes).  H rises to its maximum at an
    interior image and falls; the masses stay positive and every image keeps the total
    mass (1e-12).  With climbing, the transition-state image has H within 2e-3 of the
    barrier of the independent Newton-Krylov saddle started from it (measured
    4.9e-4 .. 5.6e-4 over the options; without climbing the top image misses it by
    1.9e-2, see test_path_saddle.py), and it is the image that climbed (the file's
    climb_image).  Along the path the fluid flows toward the growing
    droplet (DESIGN.md §3, seed Fig. 4) on both sides of the transition state: at every
    interior image but the saddle, more than 90 % of sum_j |P_j . r^_j| (r^ radial from
    the droplet centre) is inward (measured 100 %), a sign error in the choice of the
    flow on either side reverses it.  The file records the method."""
    sc = tiny_scene(update=f'"{method}"', tangent=f'"{tangent}"', reparam=f'"{reparam}"',
                    climb=str(climb).lower(), max_iter=2500)
    st = driver.run_path(sc, str(tmp_path / "p.h5"), quiet=True, su=tiny_setup)
    assert st.converged and st.residual < 1e-3, (st.iteration, st.residual)
    assert st.method == "string" and st.update == method
    k = st.saddle_index
    assert 0 < k < len(st.energy) - 1
    assert np.all(np.diff(st.energy[: k + 1]) > 0) and np.all(np.diff(st.energy[k:]) < 0)
    assert np.all(st.mass > 0)
    assert inflow(st, tiny_setup.geometry.positions, sc.box) > 0.9
    total = sc.fluid.rho_mean * np.prod(sc.box)
    assert np.abs(st.mass.sum(axis=1) - total).max() < 1e-12 * total
    if climb:
        assert st.climbing
        assert st.climb_image == k  # the image that climbed is the highest one
        nk = saddle.newton_krylov_saddle(tiny_setup, st.mass[k], rtol=1e-6)
        assert nk.converged
        assert abs(nk.free_energy - st.energy[k]) < 2e-3 * st.barrier, (nk.free_energy, st.energy[k])
