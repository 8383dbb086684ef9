"""Scenes: TOML files (``inputs/scenes/*.toml``) loaded into validated dataclasses.

Contract (DESIGN.md §6): ``name``, ``dimension``, ``box``; ``[fluid]`` with ``model``,
``A``, ``rho_v``, ``rho_l``, ``kappa``, ``rho_mean``, ``eta``, ``kT``; ``[particles]``
with ``spacing``, ``sigma``, optional ``cutoff``, ``lattice``; ``[path]`` with
``images`` and the method's own keys; optional ``[shear]`` with ``c``, ``nx``, ``eps1``,
``eps2``.  Every key not listed as required has a default.  Unknown keys and impossible
values raise :class:`SceneError` naming the key (``fluid.rho_v``...).

Units are LAMMPS ``lj`` (reduced) throughout: lengths, densities (mass/length^d),
energies, times in the units that the fluid parameters define.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path


class SceneError(ValueError):
    """A scene file has a missing, unknown or impossible key."""


@dataclass
class Fluid:
    """Double-well fluid: f(rho) = A (rho - rho_v)^2 (rho - rho_l)^2 (energy/length^d)."""

    A: float
    rho_v: float
    rho_l: float
    kappa: float
    rho_mean: float
    model: str = "doublewell"
    eta: tuple = (1.0, 1.0)  # viscosity at rho_v and rho_l
    kT: float = 0.0  # noise temperature of dynamics runs (energy); the path ignores it

    def f(self, rho):
        return self.A * (rho - self.rho_v) ** 2 * (rho - self.rho_l) ** 2

    def df(self, rho):
        u, w = rho - self.rho_v, rho - self.rho_l
        return 2 * self.A * u * w * (u + w)

    def d2f(self, rho):
        u, w = rho - self.rho_v, rho - self.rho_l
        return 2 * self.A * (u * u + w * w + 4 * u * w)

    @property
    def width(self) -> float:
        """tanh interface half-width w = sqrt(2 kappa / A) / (rho_l - rho_v) (length)."""
        return math.sqrt(2 * self.kappa / self.A) / (self.rho_l - self.rho_v)

    @property
    def tension(self) -> float:
        """Flat-interface tension gamma = sqrt(2 kappa A) (rho_l - rho_v)^3 / 6."""
        return math.sqrt(2 * self.kappa * self.A) * (self.rho_l - self.rho_v) ** 3 / 6

    @property
    def spinodal(self) -> tuple:
        c, h = 0.5 * (self.rho_v + self.rho_l), (self.rho_l - self.rho_v) / (2 * math.sqrt(3))
        return (c - h, c + h)


@dataclass
class Particles:
    spacing: float
    sigma: float
    cutoff: float | None = None  # default 3 sigma
    lattice: str = "square"  # "square" (square / simple cubic) or "hex" (hexagonal / fcc)
    kernel: str = "gaussian"  # "gaussian" (cut at rc) or "tapered" (C^2 at rc)
    quadrature: int = 2  # quadrature points per spacing and axis for the Voronoi cells
    skin: float = 0.3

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
    dt: float = 0.05  # pseudo-time step (time units)
    max_iter: int = 3000
    tol: float = 1e-3  # relative normal residual at convergence
    momentum_weight: float | str = "auto"  # lambda of |d rho|^2 + lambda |d m|^2
    climb: bool = True
    climb_after: int = 100  # iterations before the climbing image may be switched on
    climb_below: float = 1e-2  # ... and only once the relative residual is below this
    reparam: str = "linear"  # "linear" or "cubic" arc-length interpolation
    droplet_radius: float | str = "auto"  # initial droplet radius of endpoint B
    relax_dt: float | str = "auto"  # step of the endpoint relaxation (default: dt)
    relax_tol: float = 1e-6  # endpoint residual |b| relative to the initial one
    relax_max_iter: int = 20000
    relax_patience: int | str = "auto"  # plateau window: stop when the smallest |b| of a
    # window is not 1 % below that of the window before; "auto": max(500, 4 sound
    # crossings of the box), see endpoints.relax
    checkpoint_every: int = 200
    blowup_factor: float = 1e3  # stop if the residual grows by this factor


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


def _num(value, key, *, positive=False, nonneg=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"'{key}' must be a number, got {value!r}")
    if integer and not float(value).is_integer():
        raise SceneError(f"'{key}' must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise SceneError(f"'{key}' must be finite, got {value!r}")
    if positive and value <= 0:
        raise SceneError(f"'{key}' must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise SceneError(f"'{key}' must be >= 0, got {value!r}")
    return value


def validate(s: Scene) -> Scene:
    if not isinstance(s.name, str) or not s.name:
        raise SceneError(f"'name' must be a non-empty string, got {s.name!r}")
    if s.dimension not in (2, 3):
        raise SceneError(f"'dimension' must be 2 or 3, got {s.dimension!r}")
    if not isinstance(s.box, tuple) or len(s.box) != s.dimension:
        raise SceneError(f"'box' must list {s.dimension} lengths, got {s.box!r}")
    for i, L in enumerate(s.box):
        _num(L, f"box[{i}]", positive=True)
    fl = s.fluid
    if fl.model != "doublewell":
        raise SceneError(f"'fluid.model' must be \"doublewell\", got {fl.model!r}")
    _num(fl.A, "fluid.A", positive=True)
    _num(fl.rho_v, "fluid.rho_v", nonneg=True)
    _num(fl.rho_l, "fluid.rho_l", positive=True)
    if fl.rho_v >= fl.rho_l:
        raise SceneError(f"'fluid.rho_v' = {fl.rho_v} must be smaller than 'fluid.rho_l' = {fl.rho_l}")
    _num(fl.kappa, "fluid.kappa", positive=True)
    _num(fl.rho_mean, "fluid.rho_mean", positive=True)
    if not fl.rho_v < fl.rho_mean < fl.rho_l:
        raise SceneError(f"'fluid.rho_mean' = {fl.rho_mean} must lie between rho_v and rho_l")
    if not isinstance(fl.eta, tuple) or len(fl.eta) != 2:
        raise SceneError(f"'fluid.eta' must be [eta_v, eta_l], got {fl.eta!r}")
    for i, e in enumerate(fl.eta):
        _num(e, f"fluid.eta[{i}]", positive=True)
    _num(fl.kT, "fluid.kT", nonneg=True)
    p = s.particles
    _num(p.spacing, "particles.spacing", positive=True)
    _num(p.sigma, "particles.sigma", positive=True)
    if p.cutoff is not None:
        _num(p.cutoff, "particles.cutoff", positive=True)
        if p.cutoff <= p.sigma:
            raise SceneError(f"'particles.cutoff' = {p.cutoff} must be larger than sigma = {p.sigma}")
    if p.lattice not in ("square", "hex"):
        raise SceneError(f"'particles.lattice' must be \"square\" or \"hex\", got {p.lattice!r}")
    if p.kernel not in ("gaussian", "tapered"):
        raise SceneError(f"'particles.kernel' must be \"gaussian\" or \"tapered\", got {p.kernel!r}")
    _num(p.quadrature, "particles.quadrature", positive=True, integer=True)
    _num(p.skin, "particles.skin", positive=True)
    for i, L in enumerate(s.box):
        if L <= 2 * (p.rc + p.skin):
            raise SceneError(f"'box[{i}]' = {L} must exceed twice cutoff + skin = {2 * (p.rc + p.skin)}")
    pa = s.path
    _num(pa.images, "path.images", positive=True, integer=True)
    if pa.images < 3:
        raise SceneError(f"'path.images' must be >= 3, got {pa.images}")
    if pa.method not in ("projected", "simplified"):
        raise SceneError(f"'path.method' must be \"projected\" or \"simplified\", got {pa.method!r}")
    if pa.tangent not in ("upwind", "centered"):
        raise SceneError(f"'path.tangent' must be \"upwind\" or \"centered\", got {pa.tangent!r}")
    _num(pa.dt, "path.dt", positive=True)
    _num(pa.max_iter, "path.max_iter", positive=True, integer=True)
    _num(pa.tol, "path.tol", positive=True)
    if pa.momentum_weight != "auto":
        _num(pa.momentum_weight, "path.momentum_weight", positive=True)
    _num(pa.climb_after, "path.climb_after", nonneg=True, integer=True)
    _num(pa.climb_below, "path.climb_below", positive=True)
    if pa.reparam not in ("linear", "cubic"):
        raise SceneError(f"'path.reparam' must be \"linear\" or \"cubic\", got {pa.reparam!r}")
    if pa.droplet_radius != "auto":
        _num(pa.droplet_radius, "path.droplet_radius", positive=True)
        if 2 * pa.droplet_radius >= min(s.box):
            raise SceneError(f"'path.droplet_radius' = {pa.droplet_radius} does not fit in the box")
    if pa.relax_dt != "auto":
        _num(pa.relax_dt, "path.relax_dt", positive=True)
    _num(pa.relax_tol, "path.relax_tol", positive=True)
    _num(pa.relax_max_iter, "path.relax_max_iter", positive=True, integer=True)
    if pa.relax_patience != "auto":
        _num(pa.relax_patience, "path.relax_patience", positive=True, integer=True)
    _num(pa.checkpoint_every, "path.checkpoint_every", positive=True, integer=True)
    if s.shear is not None:
        sh = s.shear
        _num(sh.c, "shear.c")
        _num(sh.nx, "shear.nx", positive=True, integer=True)
        _num(sh.eps1, "shear.eps1", positive=True)
        _num(sh.eps2, "shear.eps2", positive=True)
    dy = s.dynamics
    _num(dy.steps, "dynamics.steps", positive=True, integer=True)
    _num(dy.dt, "dynamics.dt", positive=True)
    _num(dy.seed, "dynamics.seed", positive=True, integer=True)
    _num(dy.thermo_every, "dynamics.thermo_every", positive=True, integer=True)
    _num(dy.dump_every, "dynamics.dump_every", positive=True, integer=True)
    if dy.initial not in ("droplet", "uniform"):
        raise SceneError(f"'dynamics.initial' must be \"droplet\" or \"uniform\", got {dy.initial!r}")
    return s


def parse(text: str) -> Scene:
    """Scene from TOML text (raises SceneError)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"not valid TOML: {e}") from None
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
        raise SceneError(f"'box' must be a list of lengths, got {box!r}")
    s = Scene(
        name=d["name"],
        dimension=d["dimension"],
        box=tuple(float(b) if isinstance(b, (int, float)) and not isinstance(b, bool) else b for b in box),
        fluid=_build(Fluid, d["fluid"], "fluid"),
        particles=_build(Particles, d["particles"], "particles"),
        path=_build(PathSettings, d["path"], "path"),
        shear=_build(Shear, d["shear"], "shear") if "shear" in d else None,
        dynamics=_build(Dynamics, d.get("dynamics", {}), "dynamics"),
        source=text,
    )
    return validate(s)


def load(path) -> Scene:
    """Scene from a TOML file (raises SceneError, FileNotFoundError)."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"scene file not found: {p}") from None
    try:
        return parse(text)
    except SceneError as e:
        raise SceneError(f"{p}: {e}") from None
