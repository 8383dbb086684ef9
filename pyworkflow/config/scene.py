"""Scenes: TOML files (``inputs/scenes/*.toml``) loaded into validated dataclasses.

Contract (DESIGN.md §6): ``name``, ``dimension``, ``box``; ``[fluid]`` with ``model``,
``A``, ``rho_v``, ``rho_l``, ``kappa``, ``rho_mean``, ``eta``, ``kT``; ``[particles]``
with ``spacing``, ``sigma``, optional ``cutoff``, ``lattice``; ``[path]`` with
``images`` and the method's own keys; optional ``[shear]`` with ``c``, ``nx``, ``eps1``,
``eps2``.  Every key not listed as required has a default.  Unknown keys and impossible
values raise :class:`SceneError` naming the key (``fluid.rho_v``...).

Validation is strict and complete before anything is computed:

* types: integer keys take TOML integers only (``images = 20.0`` is refused, with
  the integer to write), booleans take ``true``/``false`` only (``climb = "false"``
  is refused), strings take one of their listed values;
* every key of every table is checked (range, finiteness);
* discretization (:func:`validate`, every command): each box length is a whole number
  of lattice periods; the kernel sum of a uniform lattice, which is 1 in the
  continuum, is within 5 % of 1 (``particles.sigma`` not far below the spacing); the
  cutoff is at least 2 sigma (the seed's value; the truncated Gaussian jumps by
  e^-(rc/sigma)^2 of its peak there);
* path physics (:func:`check_path`, the ``path`` and ``check`` commands): the mean
  density lies below the spinodal (else the uniform vapor is not metastable and there
  is no barrier), a droplet is stable in the box (classical nucleation theory in the
  closed box, :func:`droplet_window`), and the initial droplet fits in the box and is
  not below the critical radius.

:func:`advice` lists warnings (interface resolution, settings that cannot converge).

Units are LAMMPS ``lj`` (reduced) throughout: lengths, densities (mass/length^d),
energies, times in the units that the fluid parameters define.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pyworkflow.errors import SceneError, SceneFileNotFound  # noqa: F401 (re-exported)

INT_MAX = 2**31 - 1  # LAMMPS reads seeds, thermo and dump intervals as 32-bit integers
LATTICE_SUM_TOL = 0.05  # largest |kernel sum of a uniform lattice - 1| accepted
DROPLET_MIN_WIDTHS = 2.0  # a stable droplet needs a radius of >= this many widths w
CRITICAL_FRACTION = 0.8  # path.droplet_radius below this fraction of R* dissolves
PATH_MIN_SIGMA_RATIO = 0.9  # sigma/spacing below this: the string does not converge
# (measured on the tiny scene, analysis/study_stability.py: 1.0 converges, 0.8 stalls at a
# wrong barrier, 0.7 gives a negative one; the lattice-sum check still passes there)


@dataclass
class Fluid:
    """The fluid of a scene: a free-energy model of the registry
    (:mod:`pyworkflow.physics.models`), the gradient coefficient kappa, the mean density, the
    viscosities and the noise temperature.

    ``model = "doublewell"`` (default): f(rho) = A (rho - rho_v)^2 (rho - rho_l)^2, keys
    ``A``, ``rho_v``, ``rho_l`` (energy/length^d, densities).  ``model = "vdw"``:
    f(rho) = kT_eos rho ln(rho/(1 - b rho)) - a rho^2, keys ``kT_eos``, ``a``, ``b``;
    ``rho_v``, ``rho_l`` are then the binodal (coexistence) densities, filled in by
    :func:`validate` (given, they must agree with it).  ``eta`` = [eta_v, eta_l]: the
    viscosities at rho_v and rho_l, linear in between (the pair style's eta(rho)).
    """

    kappa: float
    rho_mean: float
    A: float | None = None
    rho_v: float | None = None
    rho_l: float | None = None
    model: str = "doublewell"
    kT_eos: float | None = None
    a: float | None = None
    b: float | None = None
    eta: tuple = (1.0, 1.0)  # viscosity at rho_v and rho_l
    kT: float = 0.0  # noise temperature of dynamics runs (energy); the path ignores it
    p_background: float | str = 0.0  # background pressure P0 of the pair style (f -> f - P0):
    # no change to the continuum (F - P0 |Omega|), it lifts the negative thermal pressure
    # of the interface that makes grid-scale mass modes unstable; "auto": the pressure
    # floor of the model (models.Model.pressure_floor, with a 10 % margin)

    @property
    def free_energy(self):
        """The :class:`pyworkflow.physics.models.Model` of this table."""
        from pyworkflow.physics import models

        key = (self.model,) + tuple(getattr(self, k, None) for k in models.SCENE_KEYS.get(self.model, ()))
        hit = self.__dict__.get("_model_cache")
        if hit is None or hit[0] != key:
            hit = (key, models.from_fluid(self))
            self.__dict__["_model_cache"] = hit
        return hit[1]

    def f(self, rho):
        return self.free_energy.f(rho)

    def df(self, rho):
        return self.free_energy.df(rho)

    def d2f(self, rho):
        return self.free_energy.d2f(rho)

    @property
    def background_pressure(self) -> float:
        """P0 of the pair style: ``p_background``, or for "auto" 1.1 x the model's
        pressure floor -min (p - omega) on [rho_v, rho_l]
        (:meth:`pyworkflow.physics.models.Model.pressure_floor`; 0 where it is >= 0)."""
        if self.p_background == "auto":
            return 1.1 * self.free_energy.pressure_floor()
        return float(self.p_background)

    @property
    def mu_coex(self) -> float:
        """Chemical potential f' at coexistence (0 for the double well)."""
        return float(self.free_energy.coexistence()["mu"])

    @property
    def width(self) -> float:
        """Flat-interface half-width (length): for the double well the tanh half-width
        w = sqrt(2 kappa / A) / (rho_l - rho_v)."""
        return self.free_energy.width(self.kappa)

    @property
    def tension(self) -> float:
        """Flat-interface tension (double well: gamma = sqrt(2 kappa A) (rho_l - rho_v)^3 / 6)."""
        return self.free_energy.tension(self.kappa)

    @property
    def spinodal(self) -> tuple:
        return tuple(float(r) for r in self.free_energy.spinodal())


@dataclass
class Particles:
    spacing: float
    sigma: float
    cutoff: float | None = None  # default 3 sigma
    lattice: str = "square"  # "square" (square / simple cubic) or "hex" (hexagonal / fcc)
    kernel: str = "tapered"  # "tapered" (C^2 at rc: conserves energy) or "gaussian" (cut at rc)
    quadrature: int = 2  # quadrature points per spacing and axis for the Voronoi cells
    skin: float = 0.3
    stabilize: float | str = "auto"  # grid-scale mass penalty eps of the pair style
    # ("auto": pyworkflow.physics.stabilize.auto_penalty, twice the smallest eps that keeps every
    # grid-scale mass mode stable; 0: the plain F_h of DESIGN.md §2)

    @property
    def rc(self) -> float:
        return self.cutoff if self.cutoff is not None else 3.0 * self.sigma


@dataclass
class PathSettings:
    """Settings of the projected string iteration (DESIGN.md §3)."""

    images: int
    method: str = "simplified"  # "simplified" (full force, then reparametrize; measured
    # ~9 % fewer iterations, same barrier) or "projected" (normal component only)
    tangent: str = "upwind"  # "upwind" (by energy) or "centered"
    dt: float | str = "auto"  # pseudo-time step (time units); "auto": 0.75 x the explicit
    # stability limit of the flow (pyworkflow.fixedpos.timestep: fastest modes and long sound waves)
    max_iter: int = 3000
    tol: float = 1e-3  # relative normal residual at convergence
    momentum_weight: float | str = "auto"  # lambda of |d rho|^2 + lambda |d m|^2
    climb: bool = True
    climb_after: int = 100  # iterations before the climbing image may be switched on
    climb_below: float = 1e-2  # ... and only once the relative residual is below this
    reparam: str = "linear"  # "linear" or "cubic" arc-length interpolation
    droplet_radius: float | str = "auto"  # initial droplet radius of endpoint B
    relax_dt: float | str = "auto"  # step of the endpoint relaxation (default: dt)
    force: str = "chemical"  # conservative force of the flow: "particle" (F^C = -dF_h/dr of
    # the pair style, DESIGN.md §3) or "chemical" (F^mu = m Q^T mu, the adjoint of the
    # mass rate: stationary at rest exactly where mu = dF_h/dm is uniform)
    relax_tol: float = 1e-6  # endpoint residual |b| relative to the initial one
    relax_max_iter: int = 20000
    relax_patience: int | str = "auto"  # plateau window: stop when the smallest |b| of a
    # window is not 1 % below that of the window before; "auto": max(500, 4 sound
    # crossings of the box), see endpoints.relax
    checkpoint_every: int = 200  # checkpoint every this many iterations ...
    checkpoint_seconds: float = 600.0  # ... or this many seconds, whichever comes first
    blowup_factor: float = 1e3  # stop if the residual grows by this factor
    stepper: str = "auto"  # "explicit" (fixed step dt), "anderson" (Anderson
    # acceleration of the same iteration, pyworkflow.path.stepper) or "auto": anderson,
    # explicit with a [shear] table (measured: 3.4x fewer iterations on the main job,
    # 2.8x more and another fixed point on shear-2d)
    anderson_memory: int = 20  # iterates the Anderson stepper remembers
    relax_stepper: str = "auto"  # endpoint relaxation: "explicit" (the physical
    # downhill flow), "anderson" (accelerated steps kept only where H = F_h + kinetic
    # falls), "minimize" (an endpoint at rest as the minimum of F_h over the masses,
    # L-BFGS: needs force = "chemical"; the flow takes over if it fails) or "auto":
    # minimize with force = "chemical" and no [shear], else explicit
    engine: str = "multi-image"  # "multi-image": all images of a rank in one LAMMPS run
    # (pair_style ... images K); "per-image": one run per image (the reference; same result)


@dataclass
class Shear:
    """External forcing of eq. (17): potential per unit mass (energy/mass)."""

    c: float
    nx: int
    eps1: float
    eps2: float


@dataclass
class Dynamics:
    steps: int = 2000
    dt: float = 0.005
    seed: int = 12345
    thermo_every: int = 100
    dump_every: int = 100
    initial: str = "droplet"  # "droplet" or "uniform"
    blowup_tol: float = 0.01  # H = F_h + kinetic rising by this fraction of its initial
    # value above its lowest value so far counts as a blow-up (friction only lowers H;
    # with noise the thermal energy 2 N d kT, with shear the forcing's work, are allowed)


@dataclass
class Scene:
    name: str
    dimension: int
    box: tuple
    fluid: Fluid
    particles: Particles
    path: PathSettings
    shear: Shear | None = None
    dynamics: Dynamics = field(default_factory=Dynamics)
    source: str = ""  # the TOML text

    @property
    def volume(self) -> float:
        return math.prod(self.box)


_TABLES = {"fluid": Fluid, "particles": Particles, "path": PathSettings, "shear": Shear,
           "dynamics": Dynamics}
_TOP = {"name", "dimension", "box"}


def _r(value, n=60) -> str:
    """repr of a value, shortened for a one-line message."""
    s = repr(value)
    return s if len(s) <= n else s[: n - 3] + "..."


def _build(cls, table: dict, prefix: str):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in table:
        if k not in fields:
            raise SceneError(f"unknown key '{prefix}.{k}' (allowed: {', '.join(sorted(fields))})")
    missing = [n for n, f in fields.items()
               if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
               and n not in table]
    if missing:
        raise SceneError(f"missing key '{prefix}.{missing[0]}'")
    kw = {}
    for k, v in table.items():
        if isinstance(v, list):
            v = tuple(v)
        kw[k] = v
    return cls(**kw)


def _num(value, key, *, positive=False, nonneg=False, integer=False, below=None):
    """A finite number (int or float, not a boolean).  ``integer``: a TOML integer."""
    if integer:
        return _int(value, key, minimum=1 if positive else (0 if nonneg else None))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"'{key}' must be a number, got {_r(value)}")
    if not math.isfinite(value):
        raise SceneError(f"'{key}' must be finite, got {value!r}")
    if positive and value <= 0:
        raise SceneError(f"'{key}' must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise SceneError(f"'{key}' must be >= 0, got {value!r}")
    if below is not None and value >= below:
        raise SceneError(f"'{key}' must be < {below}, got {value!r}")
    return value


def _int(value, key, *, minimum=None, maximum=None):
    """A TOML integer (not a float with an integer value, not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            raise SceneError(f"'{key}' must be an integer, got the float {value!r} "
                             f"(write {int(value)})")
        raise SceneError(f"'{key}' must be an integer, got {_r(value)}")
    if minimum is not None and value < minimum:
        raise SceneError(f"'{key}' must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise SceneError(f"'{key}' must be <= {maximum}, got {value}")
    return value


def _bool(value, key):
    if not isinstance(value, bool):
        raise SceneError(f"'{key}' must be true or false (a TOML boolean, without quotes), "
                         f"got {_r(value)}")
    return value


def _choice(value, key, choices):
    if not isinstance(value, str) or value not in choices:
        alts = " or ".join(f'"{c}"' for c in choices)
        raise SceneError(f"'{key}' must be {alts}, got {_r(value)}")
    return value


def _auto_or_num(value, key, **kw):
    if isinstance(value, str):
        if value != "auto":
            raise SceneError(f"'{key}' must be \"auto\" or a number, got {_r(value)}")
        return value
    return _num(value, key, **kw)


# -- lattice and kernel: the discretization ---------------------------------------

def lattice_periods(dimension, spacing, lattice):
    """Per axis: (period, what) of the lattice, and the particles per period cell."""
    if lattice == "square":
        return [(spacing, "spacing")] * dimension, 1
    if dimension == 2:
        return [(spacing, "spacing"), (spacing * math.sqrt(3), "double row height sqrt(3)*spacing")], 2
    a = spacing * math.sqrt(2)
    return [(a, "fcc cell sqrt(2)*spacing")] * 3, 4


def lattice_counts(s: "Scene") -> list:
    """Lattice periods per axis (integers); raises SceneError naming ``box[i]``."""
    per, _ = lattice_periods(s.dimension, s.particles.spacing, s.particles.lattice)
    counts = []
    for i, (L, (a, what)) in enumerate(zip(s.box, per)):
        k = L / a
        if not math.isfinite(k) or k > 1e9:
            raise SceneError(f"'box[{i}]' = {L!r} holds {k:.3g} lattice periods of "
                             f"'particles.spacing' = {s.particles.spacing!r}: far beyond any machine")
        n = round(k)
        if n < 1 or abs(k - n) > 1e-6 * max(1.0, k):
            raise SceneError(f"'box[{i}]' = {L!r} is not a multiple of the {what} {a:.6g} "
                             f"('particles.spacing' = {s.particles.spacing!r}; nearest fitting "
                             f"length: {max(1, n) * a:.6g})")
        counts.append(int(n))
    return counts


def particle_count(s: "Scene") -> int:
    _, per_cell = lattice_periods(s.dimension, s.particles.spacing, s.particles.lattice)
    return per_cell * math.prod(lattice_counts(s))


def kernel_lattice_error(dimension, lattice, spacing, sigma, rc, taper=False) -> float:
    """Kernel sum of a uniform lattice minus 1: sum_j W(r_j) v_p - 1 over the lattice
    points r_j around a particle (v_p: volume per particle).  It is 0 in the continuum;
    a large value means the particles hardly see each other (sigma << spacing)."""
    from pyworkflow.physics.kernel import Kernel

    R = min(rc, 8.0 * sigma)  # exp(-64): nothing beyond
    if R / spacing > 25:  # sigma > 3 spacing: aliasing error ~ exp(-pi^2 sigma^2/h^2)
        return 0.0
    k = Kernel(dimension, sigma, rc, taper)
    m = int(math.ceil(2 * R / spacing)) + 1
    rng = np.arange(-m, m + 1)
    if lattice == "square":
        n = np.stack(np.meshgrid(*[rng] * dimension, indexing="ij"), -1).reshape(-1, dimension)
        pts, v = n * spacing, spacing**dimension
    elif dimension == 2:
        i, j = np.meshgrid(rng, rng, indexing="ij")
        pts = np.stack([(i + 0.5 * j).ravel(), (j * math.sqrt(3) / 2).ravel()], 1) * spacing
        v = math.sqrt(3) / 2 * spacing**2
    else:
        b = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]]) * (spacing / math.sqrt(2))
        n = np.stack(np.meshgrid(rng, rng, rng, indexing="ij"), -1).reshape(-1, 3)
        pts, v = n @ b, spacing**3 / math.sqrt(2)
    r2 = np.einsum("ij,ij->i", pts, pts)
    with np.errstate(over="ignore", invalid="ignore"):
        return float(k.w(r2).sum() * v - 1.0)


# -- path physics: metastable vapor, a droplet that survives -----------------------

def mass_balance_radius(s: "Scene") -> float:
    """Radius of a droplet at rho_l that holds all the mass above rho_v."""
    from pyworkflow.physics.shapes import mass_balance_radius as radius

    fl = s.fluid
    return radius(fl.rho_mean, fl.rho_v, fl.rho_l, s.volume, s.dimension)


def droplet_window(s: "Scene"):
    """Classical nucleation theory of a droplet in the closed periodic box.

    A droplet of radius R (sharp interface, liquid at rho_l) leaves vapor at
    rho_vap(R) = (rho_mean V - rho_l V_R) / (V - V_R), of chemical potential
    mu(R) = f'(rho_vap); Laplace equilibrium needs mu - mu_c = (d-1) gamma / ((rho_l - rho_v) R)
    (the pressure jump (rho_l - rho_v)(mu - mu_c) of a slightly supersaturated fluid;
    mu_c = 0 for the double well).
    g(R) = mu(R) - (d-1) gamma / ((rho_l - rho_v) R) is negative for small R (the
    droplet dissolves), positive between the critical radius R* and the stable radius
    R_B (it grows), negative again above R_B (it shrinks back).  Returns
    dict(R_star, R_B, R_mass) or None when g < 0 everywhere: no droplet is stable in
    this box, the uniform vapor is the only minimum.  Measured on the 2D double well
    of the scenes (w = 1): droplets with R_B >= 2.1 survived the endpoint relaxation,
    R_B = 1.9 (box 13 x 13) and boxes without a window dissolved.
    """
    fl, d, V = s.fluid, s.dimension, s.volume
    dr = fl.rho_l - fl.rho_v
    lap = (d - 1) * fl.tension / dr
    Rm = mass_balance_radius(s)
    if not (math.isfinite(Rm) and math.isfinite(lap)) or Rm <= 0:
        return None
    R = np.geomspace(1e-4 * Rm, Rm, 4000)
    vr = math.pi * R * R if d == 2 else 4.0 / 3.0 * math.pi * R**3
    mu_c = fl.mu_coex
    with np.errstate(all="ignore"):
        rv = (fl.rho_mean * V - fl.rho_l * vr) / (V - vr)
        g = fl.df(rv) - mu_c - lap / R
    ok = np.isfinite(g)
    if not ok.any() or not np.any(g[ok] > 0):
        return None
    g = np.where(ok, g, -np.inf)
    i = int(np.argmax(g))
    lo = int(np.nonzero(g[: i + 1] > 0)[0][0])
    hi = i + int(np.nonzero(np.r_[g[i:] <= 0, True])[0][0])
    return dict(R_star=float(R[lo]), R_B=float(R[min(hi, len(R) - 1)]), R_mass=float(Rm))


def check_path(s: "Scene") -> "Scene":
    """Physical sanity of the path problem (raises SceneError naming the key):
    a metastable uniform vapor, a droplet that survives in the box, an initial droplet
    that fits and is not below the critical radius.  Dynamics runs do not need it."""
    fl = s.fluid
    a, b = fl.spinodal
    if a <= fl.rho_mean <= b:
        raise SceneError(
            f"'fluid.rho_mean' = {fl.rho_mean!r} lies inside the spinodal ({a:.4g}, {b:.4g}): "
            f"the uniform vapor is unstable there (f''(rho_mean) = {fl.d2f(fl.rho_mean):.3g} < 0), "
            f"not metastable, so there is no barrier to compute; use rho_v < rho_mean < {a:.4g}")
    if fl.rho_mean > b:
        raise SceneError(
            f"'fluid.rho_mean' = {fl.rho_mean!r} lies above the spinodal ({a:.4g}, {b:.4g}): the "
            f"uniform state is a metastable liquid, not a supersaturated vapor, and the path of "
            f"this program goes from vapor to droplet; use rho_v < rho_mean < {a:.4g}")
    try:
        win = droplet_window(s)
    except (OverflowError, ZeroDivisionError, ValueError):
        win = None
    w = fl.width
    box = "box " + " x ".join(f"{L:g}" for L in s.box)
    if win is None:
        raise SceneError(
            f"'fluid.rho_mean' = {fl.rho_mean!r}: no droplet is stable in this {box} "
            f"(classical nucleation theory: the vapor a droplet leaves behind is never "
            f"supersaturated enough for its Laplace pressure), so endpoint B would dissolve; "
            f"raise fluid.rho_mean or enlarge the box")
    if win["R_B"] < DROPLET_MIN_WIDTHS * w:
        raise SceneError(
            f"'fluid.rho_mean' = {fl.rho_mean!r}: the stable droplet of this {box} would have "
            f"a radius of about {win['R_B']:.3g}, less than {DROPLET_MIN_WIDTHS:g} interface "
            f"widths (w = {w:.3g}), so endpoint B would dissolve; raise fluid.rho_mean or "
            f"enlarge the box")
    p = s.particles
    if p.sigma < PATH_MIN_SIGMA_RATIO * p.spacing:
        raise SceneError(
            f"'particles.sigma' = {p.sigma!r} is {p.sigma / p.spacing:.3g} spacings: the discretization "
            f"is too coarse for the path (below {PATH_MIN_SIGMA_RATIO:g} spacings the particles hardly "
            f"couple and the string stalls at a wrong or negative barrier, measured); use sigma >= "
            f"{PATH_MIN_SIGMA_RATIO * p.spacing:.6g} (the scenes use 1.2 spacings)")
    pa = s.path
    if pa.droplet_radius == "auto":
        R, key, val = win["R_mass"], "fluid.rho_mean", fl.rho_mean
    else:
        R, key, val = float(pa.droplet_radius), "path.droplet_radius", pa.droplet_radius
        if R < CRITICAL_FRACTION * win["R_star"]:
            raise SceneError(
                f"'path.droplet_radius' = {pa.droplet_radius!r} is below the critical radius "
                f"(about {win['R_star']:.3g} by classical nucleation theory): the initial "
                f"droplet would dissolve; use at least {win['R_star']:.3g} (or \"auto\")")
    if 2 * (R + w) >= min(s.box):
        raise SceneError(
            f"'{key}' = {val!r}: "
            f"the initial droplet (radius {R:.3g} and interface width {w:.3g}) does not fit "
            f"in the {box}: it would touch its periodic images")
    return s


def advice(s: "Scene") -> list:
    """Warnings: settings that run but may not mean what the user expects."""
    out = []
    fl, p, pa = s.fluid, s.particles, s.path
    w = fl.width
    if p.sigma > w:
        out.append(f"'particles.sigma' = {p.sigma!r} exceeds the interface half-width "
                   f"w = {w:.3g}: the kernel smooths the interface more than the physics, "
                   f"the barrier depends on sigma")
    if p.spacing > 0.5 * w:
        out.append(f"'particles.spacing' = {p.spacing!r} is more than half the interface half-width "
                   f"w = {w:.3g}: the discretization is coarse, the barrier is off by several % "
                   f"(measured at spacing w/2: +3 % on the main scene, +12 % on a nucleus of R* ~ w; "
                   f"at spacing w: +41 %); `python -m pyworkflow refine` extrapolates it")
    if pa.climb and pa.climb_after >= pa.max_iter:
        out.append(f"'path.climb_after' = {pa.climb_after} >= 'path.max_iter' = {pa.max_iter}: "
                   f"the climbing image never starts, so the path cannot converge")
    return out


# -- the whole scene ---------------------------------------------------------------

def validate(s: Scene) -> Scene:
    """Types, ranges and discretization of every key (raises SceneError)."""
    if not isinstance(s.name, str) or not s.name.strip():
        raise SceneError(f"'name' must be a non-empty string, got {_r(s.name)}")
    if isinstance(s.dimension, bool) or not isinstance(s.dimension, int):
        _int(s.dimension, "dimension")
    if s.dimension not in (2, 3):
        raise SceneError(f"'dimension' must be 2 or 3, got {_r(s.dimension)}")
    if not isinstance(s.box, tuple) or len(s.box) != s.dimension:
        raise SceneError(f"'box' must list {s.dimension} lengths, got {_r(s.box)}")
    for i, L in enumerate(s.box):
        _num(L, f"box[{i}]", positive=True)
    fl = s.fluid
    _fluid_model(fl)
    _num(fl.kappa, "fluid.kappa", positive=True)
    _num(fl.rho_mean, "fluid.rho_mean", positive=True)
    if not fl.rho_v < fl.rho_mean < fl.rho_l:
        raise SceneError(f"'fluid.rho_mean' = {fl.rho_mean} must lie between rho_v and rho_l")
    if not isinstance(fl.eta, tuple) or len(fl.eta) != 2:
        raise SceneError(f"'fluid.eta' must be [eta_v, eta_l], got {_r(fl.eta)}")
    for i, e in enumerate(fl.eta):
        _num(e, f"fluid.eta[{i}]", positive=True)
    _num(fl.kT, "fluid.kT", nonneg=True)
    _auto_or_num(fl.p_background, "fluid.p_background", nonneg=True)
    p = s.particles
    _num(p.spacing, "particles.spacing", positive=True)
    _num(p.sigma, "particles.sigma", positive=True)
    if p.cutoff is not None:
        _num(p.cutoff, "particles.cutoff", positive=True)
        if p.cutoff <= p.sigma:
            raise SceneError(f"'particles.cutoff' = {p.cutoff} must be larger than sigma = {p.sigma}")
    scaled = [("fluid.A", fl.A), ("fluid.kT_eos", fl.kT_eos), ("fluid.b", fl.b),
              ("fluid.rho_l", fl.rho_l), ("fluid.kappa", fl.kappa),
              ("fluid.rho_mean", fl.rho_mean), ("particles.spacing", p.spacing),
              ("particles.sigma", p.sigma), ("particles.cutoff", p.cutoff)]
    scaled += [(f"box[{i}]", L) for i, L in enumerate(s.box)]
    for k, v in scaled:
        if v is not None and not 1e-100 < v < 1e100:
            raise SceneError(f"'{k}' = {v!r} is outside the range 1e-100 .. 1e100 that "
                             f"double precision handles here")
    _choice(p.lattice, "particles.lattice", ("square", "hex"))
    _choice(p.kernel, "particles.kernel", ("gaussian", "tapered"))
    _auto_or_num(p.stabilize, "particles.stabilize", nonneg=True)
    _int(p.quadrature, "particles.quadrature", minimum=1, maximum=64)
    _num(p.skin, "particles.skin", positive=True)
    for i, L in enumerate(s.box):
        if L <= 2 * (p.rc + p.skin):
            raise SceneError(f"'box[{i}]' = {L} must exceed twice cutoff + skin = {2 * (p.rc + p.skin)}")
    pa = s.path
    _int(pa.images, "path.images", minimum=3)
    _choice(pa.method, "path.method", ("projected", "simplified"))
    _choice(pa.tangent, "path.tangent", ("upwind", "centered"))
    _choice(pa.force, "path.force", ("particle", "chemical"))
    _auto_or_num(pa.dt, "path.dt", positive=True)
    _int(pa.max_iter, "path.max_iter", minimum=1)
    _num(pa.tol, "path.tol", positive=True, below=1)
    _auto_or_num(pa.momentum_weight, "path.momentum_weight", positive=True)
    _bool(pa.climb, "path.climb")
    _int(pa.climb_after, "path.climb_after", minimum=0)
    _num(pa.climb_below, "path.climb_below", positive=True)
    _choice(pa.reparam, "path.reparam", ("linear", "cubic"))
    _choice(pa.stepper, "path.stepper", ("auto", "explicit", "anderson"))
    _int(pa.anderson_memory, "path.anderson_memory", minimum=1)
    _choice(pa.relax_stepper, "path.relax_stepper", ("auto", "explicit", "anderson", "minimize"))
    if pa.relax_stepper == "minimize" and pa.force != "chemical":
        raise SceneError("'path.relax_stepper' = \"minimize\" needs 'path.force' = \"chemical\" "
                         "(only there are the flow's states at rest the critical points of F_h), "
                         f"got 'path.force' = {_r(pa.force)}")
    _choice(pa.engine, "path.engine", ("multi-image", "per-image"))
    _auto_or_num(pa.droplet_radius, "path.droplet_radius", positive=True)
    if pa.droplet_radius != "auto" and 2 * pa.droplet_radius >= min(s.box):
        raise SceneError(f"'path.droplet_radius' = {pa.droplet_radius} does not fit in the box")
    _auto_or_num(pa.relax_dt, "path.relax_dt", positive=True)
    _num(pa.relax_tol, "path.relax_tol", positive=True, below=1)
    _int(pa.relax_max_iter, "path.relax_max_iter", minimum=1)
    if pa.relax_patience != "auto":
        _int(pa.relax_patience, "path.relax_patience", minimum=1)
    _int(pa.checkpoint_every, "path.checkpoint_every", minimum=1)
    _num(pa.checkpoint_seconds, "path.checkpoint_seconds", positive=True)
    _num(pa.blowup_factor, "path.blowup_factor", positive=True)
    if pa.blowup_factor <= 1:
        raise SceneError(f"'path.blowup_factor' must be > 1, got {pa.blowup_factor!r}")
    if s.shear is not None:
        sh = s.shear
        _num(sh.c, "shear.c")
        _int(sh.nx, "shear.nx", minimum=1, maximum=INT_MAX)
        _num(sh.eps1, "shear.eps1", positive=True)
        _num(sh.eps2, "shear.eps2", positive=True)
    dy = s.dynamics
    _int(dy.steps, "dynamics.steps", minimum=1)
    _num(dy.dt, "dynamics.dt", positive=True)
    _int(dy.seed, "dynamics.seed", minimum=1, maximum=INT_MAX)
    _int(dy.thermo_every, "dynamics.thermo_every", minimum=1, maximum=INT_MAX)
    _int(dy.dump_every, "dynamics.dump_every", minimum=1, maximum=INT_MAX)
    _choice(dy.initial, "dynamics.initial", ("droplet", "uniform"))
    _num(dy.blowup_tol, "dynamics.blowup_tol", positive=True)
    # discretization: a whole lattice, a kernel that the lattice resolves
    try:
        _discretization(s)
    except (OverflowError, ZeroDivisionError, FloatingPointError) as e:
        raise SceneError(f"'particles' and 'box' give numbers out of range ({e})") from None
    return s


def _fluid_model(fl: Fluid):
    """The model of ``[fluid]`` and its keys (raises SceneError naming the key); for
    "vdw" fills rho_v, rho_l with the binodal densities."""
    from pyworkflow.physics import models

    _choice(fl.model, "fluid.model", tuple(models.MODELS))
    own = models.SCENE_KEYS[fl.model]
    for name, keys in models.SCENE_KEYS.items():
        for k in keys:
            if (name != fl.model and k not in own and k not in ("rho_v", "rho_l")
                    and getattr(fl, k) is not None):
                raise SceneError(f"'fluid.{k}' is a key of model \"{name}\", not of "
                                 f"'fluid.model' = \"{fl.model}\" (keys: {', '.join(own)})")
    for k in own:
        if getattr(fl, k) is None:
            raise SceneError(f"missing key 'fluid.{k}' ('fluid.model' = \"{fl.model}\" needs "
                             f"{', '.join(own)})")
    if fl.model == "doublewell":
        _num(fl.A, "fluid.A", positive=True)
        _num(fl.rho_v, "fluid.rho_v", nonneg=True)
        _num(fl.rho_l, "fluid.rho_l", positive=True)
        if fl.rho_v >= fl.rho_l:
            raise SceneError(f"'fluid.rho_v' = {fl.rho_v} must be smaller than 'fluid.rho_l' = {fl.rho_l}")
        return
    # van der Waals: f = kT_eos rho ln(rho/(1 - b rho)) - a rho^2
    _num(fl.kT_eos, "fluid.kT_eos", positive=True)
    _num(fl.a, "fluid.a", positive=True)
    _num(fl.b, "fluid.b", positive=True)
    for k in ("kT_eos", "a", "b"):
        v = getattr(fl, k)
        if not 1e-100 < v < 1e100:
            raise SceneError(f"'fluid.{k}' = {v!r} is outside the range 1e-100 .. 1e100 that "
                             f"double precision handles here")
    m = models.make("vdw", kT_eos=fl.kT_eos, a=fl.a, b=fl.b)
    rc, Tc = m.critical
    if not fl.kT_eos < Tc * (1 - 1e-6):
        raise SceneError(f"'fluid.kT_eos' = {fl.kT_eos!r} is not below the critical temperature "
                         f"8a/(27b) = {Tc:.6g} of the van der Waals fluid: no liquid-vapor "
                         f"coexistence (lower kT_eos or raise fluid.a)")
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rv, rl = m.binodal()
            m.spinodal()
        if not (math.isfinite(rv) and math.isfinite(rl) and 0 < rv < rl < 1 / fl.b):
            raise ValueError("binodal out of range")
    except (ValueError, ArithmeticError, RuntimeError) as e:
        raise SceneError(f"'fluid.kT_eos' = {fl.kT_eos!r}: the binodal of the van der Waals "
                         f"fluid (a = {fl.a!r}, b = {fl.b!r}) cannot be computed in double "
                         f"precision ({e}); use kT_eos/kT_c between 0.5 and 0.99") from None
    for k, v in (("rho_v", rv), ("rho_l", rl)):
        given = getattr(fl, k)
        if given is None:
            setattr(fl, k, float(v))
        else:
            _num(given, f"fluid.{k}", positive=True)
            if abs(given - v) > 1e-6 * v:
                raise SceneError(f"'fluid.{k}' = {given!r}: with 'fluid.model' = \"vdw\" it is "
                                 f"the binodal density {v:.10g} of kT_eos, a, b (leave it out)")


def _discretization(s: Scene):
    p = s.particles
    lattice_counts(s)
    if p.rc < 2 * p.sigma:
        jump = math.exp(-((p.rc / p.sigma) ** 2))
        raise SceneError(f"'particles.cutoff' = {p.cutoff!r} is below 2 sigma = {2 * p.sigma:.6g}: "
                         f"the truncated Gaussian jumps by {100 * jump:.3g} % of its peak at the "
                         f"cutoff (use 2 sigma, the seed's value, or the default 3 sigma)")
    err = kernel_lattice_error(s.dimension, p.lattice, p.spacing, p.sigma, p.rc, p.kernel == "tapered")
    if not abs(err) <= LATTICE_SUM_TOL:
        raise SceneError(
            f"'particles.sigma' = {p.sigma!r} is too small for 'particles.spacing' = {p.spacing!r} "
            f"(sigma/spacing = {p.sigma / p.spacing:.3g}): the kernel sum of a uniform lattice, 1 in "
            f"the continuum, is off by {100 * abs(err):.3g} % (more than {100 * LATTICE_SUM_TOL:g} %), "
            f"so the particles hardly overlap and the discrete free energy means nothing; use "
            f"sigma >= 0.75 spacing (the scenes use 1.2)")


def from_dict(d: dict, source: str = "") -> Scene:
    """Scene from a parsed TOML table (raises SceneError)."""
    if not isinstance(d, dict):
        raise SceneError("a scene is a TOML table")
    for k in d:
        if k not in _TOP and k not in _TABLES:
            raise SceneError(f"unknown key '{k}'")
    for k in ("name", "dimension", "box", "fluid", "particles", "path"):
        if k not in d:
            raise SceneError(f"missing key '{k}'")
    for k in _TABLES:
        if k in d and not isinstance(d[k], dict):
            raise SceneError(f"'{k}' must be a table ([{k}])")
    box = d["box"]
    if not isinstance(box, list):
        raise SceneError(f"'box' must be a list of lengths, got {_r(box)}")
    s = Scene(
        name=d["name"],
        dimension=d["dimension"],
        box=tuple(float(b) if isinstance(b, (int, float)) and not isinstance(b, bool) else b for b in box),
        fluid=_build(Fluid, d["fluid"], "fluid"),
        particles=_build(Particles, d["particles"], "particles"),
        path=_build(PathSettings, d["path"], "path"),
        shear=_build(Shear, d["shear"], "shear") if "shear" in d else None,
        dynamics=_build(Dynamics, d.get("dynamics", {}), "dynamics"),
        source=source,
    )
    return validate(s)


def parse(text: str) -> Scene:
    """Scene from TOML text (raises SceneError)."""
    if not isinstance(text, str):
        raise SceneError("a scene is TOML text")
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"not valid TOML: {e}") from None
    return from_dict(d, text)


def load(path) -> Scene:
    """Scene from a TOML file (raises SceneError; SceneFileNotFound, which is also a
    FileNotFoundError, when the file does not exist)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneFileNotFound(f"scene file not found: {p}") from None
    except IsADirectoryError:
        raise SceneError(f"{p} is a directory, not a scene file (give a .toml file)") from None
    except UnicodeDecodeError:
        raise SceneError(f"{p}: not a text file (a scene is a TOML text file)") from None
    except OSError as e:
        raise SceneError(f"cannot read scene file {p}: {e.strerror or e}") from None
    try:
        return parse(text)
    except SceneError as e:
        raise SceneError(f"{p}: {e}") from None
