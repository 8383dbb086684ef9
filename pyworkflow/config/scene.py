"""Scenes: TOML files (``inputs/scenes/*.toml``) loaded into validated dataclasses.

Contract (DESIGN.md §6): ``name``, ``dimension``, ``box``; ``[fluid]`` with ``model``,
``A``, ``rho_v``, ``rho_l``, ``kappa``, ``rho_mean``, ``eta``, ``kT``; ``[particles]``
with ``spacing``, ``sigma``, optional ``cutoff``, ``lattice``; ``[path]`` with
``images`` and the method's own keys; optional ``[shear]`` with ``c``, ``nx``, ``eps1``,
``eps2``; optional ``[wall]`` with ``normal``, ``contact_angle``, ``model``, ``range``, ``thickness``,
``solid_density`` and an optional ``[wall.pattern]`` (``kind``, ``period``, ``width``,
``depth``).  Every key not listed as required has a default.  Unknown keys and impossible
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

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pyworkflow.config.advice import advice  # noqa: F401 (the scene's API)
from pyworkflow.config.checks import check_path, validate  # noqa: F401
from pyworkflow.config.coerce import _build, _r
from pyworkflow.config.discretization import lattice_counts, particle_count  # noqa: F401
from pyworkflow.config.nucleation import droplet_window, mass_balance_radius  # noqa: F401
from pyworkflow.errors import SceneError, SceneFileNotFound  # noqa: F401 (re-exported)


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
        from pyworkflow.config.plan import p_background_of

        return p_background_of(self)[0]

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
    method: str = "string"  # "string" (the seed's recipe) or "gmam" (the minimum action
    # path, pyworkflow.path.mam, from the string's path; needs friction)
    gmam_rounds: int = 50  # path.method = "gmam": rounds of L-BFGS at most (pyworkflow.path.gmam_run)
    gmam_inner: int = 200  # ... L-BFGS iterations per round (a checkpoint after each round)
    gmam_tol: float = 1e-6  # ... converged when the action changes less than this per round
    update: str = "simplified"  # the string's update: "simplified" (full force, then
    # reparametrize; measured ~9 % fewer iterations, same barrier) or "projected" (normal
    # component only); before 0.8 spelled path.method = "simplified" / "projected"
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
    # (pair_style ... images K); "per-image": one run per image (the reference; same result);
    # "array": all images in one batched JAX call (pyworkflow.arrays, same numbers)
    device: str = "auto"  # where the array engine runs: "auto" (a GPU if JAX sees one, else
    # the CPU with a notice), "cpu" or "gpu" (no GPU visible: the CPU, with a notice)


@dataclass
class Shear:
    """External forcing of eq. (17): potential per unit mass (energy/mass)."""

    c: float
    nx: int
    eps1: float
    eps2: float


@dataclass
class Wall:
    """Flat walls (DESIGN.md §6 "Walls", :mod:`pyworkflow.physics.walls`): the planes at 0
    and at the box length on axis ``normal`` ("x", "y", "z"; that axis is not periodic
    for the fluid, ``box`` is the fluid's domain), ``contact_angle`` in degrees (0, 180)
    (90: neutral), mapped to the pair style's eps_w by the continuum's Young relation;
    ``eps_w`` (energy length^d / mass^2) sets the style's parameter directly instead of
    ``contact_angle`` (exactly one of the two; ``check`` prints the continuum's angle).
    ``model``: "mirror" (default: the wall atoms are the mirror images of the fluid's
    atoms across the wall, with their masses; a neutral wall is then exactly a mirror
    plane; wetting by a potential of ``range`` l, a length, "auto": two interface widths)
    or "solid" (frozen atoms of fixed density ``solid_density`` rho_s,
    mass/length^d, "auto": 2 rho_v, in a slab of ``thickness``: a length, a whole number
    of spacings >= the cutoff, "auto": ceil(cutoff / spacing) rows; both keys of the
    "solid" model only)."""

    normal: str
    contact_angle: float | None = None
    eps_w: float | None = None  # the pair style's wetting knob set directly (instead of
    # contact_angle: exactly one of the two)
    model: str = "mirror"
    range: float | str = "auto"  # the mirror wall's wetting range (length; "auto": 2 widths)
    thickness: float | str = "auto"
    solid_density: float | str = "auto"
    pattern: "Pattern | None" = None  # [wall.pattern]: grooves or pillars on the lower wall


@dataclass
class Pattern:
    """A patterned lower wall (``[wall.pattern]``, DESIGN.md §6 "Walls",
    :mod:`pyworkflow.physics.pattern`): solid blocks of the wall's own material standing
    on the lower wall of a mirror-model ``[wall]``, periodic along the first lateral axis
    u (2D: x with the wall normal to y).  ``kind`` "grooves": grooves of ``width`` cut
    into a solid of ``depth`` (the solid fills the rest of each ``period``); "pillars":
    pillars of ``width`` and height ``depth`` (in 3D square posts, periodic along both
    lateral axes).  Lengths (lj) are whole numbers of spacings; ``period`` divides the
    lateral box.  Every face of the solid is a mirror wall with the wall's contact angle."""

    period: float
    width: float
    depth: float
    kind: str = "grooves"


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
    wall: Wall | None = None
    source: str = ""  # the TOML text

    @property
    def volume(self) -> float:
        return math.prod(self.box)


_TABLES = {"fluid": Fluid, "particles": Particles, "path": PathSettings, "shear": Shear,
           "dynamics": Dynamics, "wall": Wall}
_TOP = {"name", "dimension", "box"}


def _legacy_path(table):
    """The [path] table with the spelling before 0.8, path.method = "simplified" or
    "projected" (the string's update), read as path.update (the method is the string)."""
    if not isinstance(table, dict) or table.get("method") not in ("simplified", "projected"):
        return table
    t = dict(table)
    if "update" in t and t["update"] != t["method"]:
        raise SceneError(f"'path.method' = \"{t['method']}\" (the update's spelling before 0.8) "
                         f"contradicts 'path.update' = {_r(t['update'])}")
    t["update"] = t.pop("method")
    return t


def _wall(t: dict) -> Wall:
    """The [wall] table with its optional [wall.pattern] sub-table."""
    t = dict(t)
    pat = t.pop("pattern", None)
    if pat is not None and not isinstance(pat, dict):
        raise SceneError(f"'wall.pattern' must be a table ([wall.pattern]), got {_r(pat)}")
    w = _build(Wall, t, "wall")
    if pat is not None:
        w.pattern = _build(Pattern, pat, "wall.pattern")
    return w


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
        path=_build(PathSettings, _legacy_path(d["path"]), "path"),
        shear=_build(Shear, d["shear"], "shear") if "shear" in d else None,
        dynamics=_build(Dynamics, d.get("dynamics", {}), "dynamics"),
        source=source,
        wall=_wall(d["wall"]) if "wall" in d else None,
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
