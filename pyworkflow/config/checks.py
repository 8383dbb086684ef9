"""The checks of a scene: types, ranges and discretization of every key
(:func:`validate`, every command) and the physics of the path problem
(:func:`check_path`, the ``path`` and ``check`` commands)."""

from __future__ import annotations

import math

from pyworkflow.config import choices as C
from pyworkflow.config.coerce import _auto_or_num, _bool, _choice, _int, _num, _r
from pyworkflow.config.discretization import check_discretization
from pyworkflow.config.nucleation import droplet_window
from pyworkflow.errors import SceneError

INT_MAX = 2**31 - 1  # LAMMPS reads seeds, thermo and dump intervals as 32-bit integers
DROPLET_MIN_WIDTHS = 2.0  # a stable droplet needs a radius of >= this many widths w
CRITICAL_FRACTION = 0.8  # path.droplet_radius below this fraction of R* dissolves
BLOWUP_MIN = 10.0  # smallest path.blowup_factor: a converging string's residual rises up
# to 3.8x above its running best (measured: climbing switch, Anderson restarts, on the main
# job and its variants), which a factor near 1 would call a blow-up
MACH_MAX = 1.0  # largest Mach number of the forcing's Stokes flow (the seed's c = 0.05 on
# shear-2d: 0.06; c = 10: 12.5, which the fixed-position flow cannot hold)
HAND_SET_MAX = 1e3  # particles.stabilize, fluid.p_background at most this many times their
# scale, path.momentum_weight within this factor of its natural value (measured: stabilize
# = 1e50 gave 148 s without progress, p_background = 1e6 a rising residual for 300 s,
# momentum_weight = 1e-300 a blow-up blamed on the step)
PATH_MIN_SIGMA_RATIO = 0.9  # sigma/spacing below this: the string does not converge
# (measured on the tiny scene, analysis/study_stability.py: 1.0 converges, 0.8 stalls at a
# wrong barrier, 0.7 gives a negative one; the lattice-sum check still passes there)


def validate(s):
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
    _check_fluid(s.fluid)
    _check_particles(s)
    _check_path_keys(s)
    if s.shear is not None:
        _check_shear(s.shear)
    _check_dynamics(s.dynamics)
    if s.wall is not None:
        _check_wall(s)
    # discretization: a whole lattice, a kernel that the lattice resolves
    try:
        check_discretization(s)
    except (OverflowError, ZeroDivisionError, FloatingPointError) as e:
        raise SceneError(f"'particles' and 'box' give numbers out of range ({e})") from None
    return s


def _check_fluid(fl):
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


def _check_particles(s):
    fl, p = s.fluid, s.particles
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
    _choice(p.lattice, "particles.lattice", C.allowed(C.Lattice))
    _choice(p.kernel, "particles.kernel", C.allowed(C.KernelKind))
    _auto_or_num(p.stabilize, "particles.stabilize", nonneg=True)
    _int(p.quadrature, "particles.quadrature", minimum=1, maximum=64)
    _num(p.skin, "particles.skin", positive=True)
    for i, L in enumerate(s.box):
        if L <= 2 * (p.rc + p.skin):
            raise SceneError(f"'box[{i}]' = {L} must exceed twice cutoff + skin = {2 * (p.rc + p.skin)}")


def _check_path_keys(s):
    pa = s.path
    _int(pa.images, "path.images", minimum=3)
    _choice(pa.method, "path.method", C.allowed(C.Method))
    _choice(pa.update, "path.update", C.allowed(C.Update))
    _int(pa.gmam_rounds, "path.gmam_rounds", minimum=1)
    _int(pa.gmam_inner, "path.gmam_inner", minimum=1)
    _num(pa.gmam_tol, "path.gmam_tol", positive=True, below=1)
    _choice(pa.tangent, "path.tangent", C.allowed(C.Tangent))
    _choice(pa.force, "path.force", C.allowed(C.Force))
    _auto_or_num(pa.dt, "path.dt", positive=True)
    _int(pa.max_iter, "path.max_iter", minimum=1)
    _num(pa.tol, "path.tol", positive=True, below=1)
    _auto_or_num(pa.momentum_weight, "path.momentum_weight", positive=True)
    _bool(pa.climb, "path.climb")
    _int(pa.climb_after, "path.climb_after", minimum=0)
    _num(pa.climb_below, "path.climb_below", positive=True)
    _choice(pa.reparam, "path.reparam", C.allowed(C.Reparam))
    if pa.update == C.Update.SIMPLIFIED and (pa.reparam == C.Reparam.CUBIC
                                            or pa.tangent == C.Tangent.CENTERED):
        key, val = (("path.reparam", pa.reparam) if pa.reparam == C.Reparam.CUBIC
                    else ("path.tangent", pa.tangent))
        raise SceneError(f"'{key}' = \"{val}\" does not converge with 'path.update' = "
                         f"\"simplified\" (the default): the simplified update moves images by "
                         f"the full force and relies on the reparametrization to remove its "
                         f"tangential part, which the {val} one does not do exactly, so the "
                         f"normal residual stalls at 1e-2 .. 2e-2 (measured: 1.5e-2 after 1,500 "
                         f"iterations on droplet-2d-small, 1.6e-2 after 3,000 with Anderson); use "
                         f"'path.update' = \"projected\" with it")
    _choice(pa.stepper, "path.stepper", C.allowed(C.StringStepper, auto=True))
    _int(pa.anderson_memory, "path.anderson_memory", minimum=1)
    _choice(pa.relax_stepper, "path.relax_stepper", C.allowed(C.RelaxStepper, auto=True))
    if pa.relax_stepper == "minimize" and pa.force != "chemical":
        raise SceneError("'path.relax_stepper' = \"minimize\" needs 'path.force' = \"chemical\" "
                         "(only there are the flow's states at rest the critical points of F_h), "
                         f"got 'path.force' = {_r(pa.force)}")
    _choice(pa.engine, "path.engine", C.allowed(C.EngineKind))
    _choice(pa.device, "path.device", C.allowed(C.Device))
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
    if pa.blowup_factor < BLOWUP_MIN:
        raise SceneError(f"'path.blowup_factor' = {pa.blowup_factor!r} must be at least "
                         f"{BLOWUP_MIN:g}: a converging string's residual rises up to 3.8 x above "
                         f"its best at times (measured), which a smaller factor reports as a "
                         f"blow-up (default 1e3)")


def _check_shear(sh):
    _num(sh.c, "shear.c")
    _int(sh.nx, "shear.nx", minimum=1, maximum=INT_MAX)
    _num(sh.eps1, "shear.eps1", positive=True)
    _num(sh.eps2, "shear.eps2", positive=True)


def _check_wall(s):
    """The [wall] table (pyworkflow.physics.walls): a normal axis of the scene, an angle
    strictly between 0 and 180 degrees, the model "mirror" or "solid" (a slab of whole
    rows reaching the cutoff and a positive solid density: the "solid" model's keys);
    walls need the square lattice and no [shear] table yet."""
    w, p = s.wall, s.particles
    axes = ("x", "y", "z")[: s.dimension]
    _choice(w.normal, "wall.normal", axes)
    if (w.contact_angle is None) == (w.eps_w is None):
        raise SceneError("'wall.contact_angle' or 'wall.eps_w': give exactly one of the two "
                         "(the angle is mapped to eps_w by the continuum's Young relation)")
    if w.eps_w is not None:
        _num(w.eps_w, "wall.eps_w")
    else:
        _num(w.contact_angle, "wall.contact_angle")
    if w.contact_angle is not None and not 0.0 < w.contact_angle < 180.0:
        raise SceneError(f"'wall.contact_angle' = {w.contact_angle!r} must lie strictly between 0 "
                         f"and 180 degrees (90: a neutral wall)")
    _choice(w.model, "wall.model", ("mirror", "solid"))
    _auto_or_num(w.range, "wall.range", positive=True)
    if w.model == "solid" and w.range != "auto":
        raise SceneError(f"'wall.range' = {_r(w.range)} belongs to wall.model = \"mirror\" (the "
                         f"solid wall wets through its pair term, of the kernel's range)")
    if w.model == "mirror":
        for key in ("thickness", "solid_density"):
            if getattr(w, key) != "auto":
                raise SceneError(f"'wall.{key}' = {_r(getattr(w, key))} belongs to wall.model = "
                                 f"\"solid\"; the mirror wall's atoms are the fluid's mirror "
                                 f"images (no density or thickness of their own): remove the key "
                                 f"or set wall.model = \"solid\"")
    if w.thickness != "auto":
        _auto_or_num(w.thickness, "wall.thickness", positive=True)
        k = w.thickness / p.spacing if isinstance(p.spacing, (int, float)) else 0
        if abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise SceneError(f"'wall.thickness' = {w.thickness!r} must be a whole number of "
                             f"spacings ({p.spacing!r}): the solid continues the fluid's lattice")
        if w.thickness < p.rc - 1e-9:
            raise SceneError(f"'wall.thickness' = {w.thickness!r} must be at least the cutoff "
                             f"{p.rc:.6g}: a thinner wall lets the fluid see through it (use \"auto\": "
                             f"{math.ceil(p.rc / p.spacing - 1e-9) * p.spacing:.6g})")
    _auto_or_num(w.solid_density, "wall.solid_density", positive=True)
    if p.lattice != "square":
        raise SceneError(f"'particles.lattice' = {_r(p.lattice)} with a [wall] table: walls are "
                         f"built on the square lattice only (use \"square\")")
    if s.shear is not None:
        raise SceneError("a scene with both [wall] and [shear] is not supported yet (the "
                         "forcing's layers assume a periodic y axis)")
    if s.path.engine == "array":
        raise SceneError("'path.engine' = \"array\" does not handle a [wall] table yet; use "
                         "\"multi-image\" or \"per-image\"")
    if s.path.method == "gmam":
        raise SceneError("'path.method' = \"gmam\" does not handle a [wall] table yet (it runs on "
                         "the array engine); use \"string\"")
    if w.pattern is not None:
        _check_pattern(s)


def _check_pattern(scene) -> None:
    """The pattern's keys (SceneError naming the key): kind, whole spacings, the window
    inside the period, the period dividing the lateral box, the depth leaving room for
    the film and its vapor, the mirror model, a cutoff of fluid between the blocks and two
    of solid in them."""
    from pyworkflow.physics.pattern import film_levels, patterned_axes

    p, w, pa = scene.wall.pattern, scene.wall, scene.particles
    _choice(p.kind, "wall.pattern.kind", ("grooves", "pillars"))
    for k in ("period", "width", "depth"):
        _num(getattr(p, k), f"wall.pattern.{k}", positive=True)
    if w.model != "mirror":
        raise SceneError(f"'wall.pattern' needs wall.model = \"mirror\" (the pattern stands on "
                         f"the mirror wall), got {_r(w.model)}")
    dx = pa.spacing

    def whole(v, key, unit=dx, what="spacings"):
        k = v / unit
        if abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise SceneError(f"'{key}' = {v!r} must be a whole number of {what} ({unit:g}): the "
                             f"solid's edges lie between the lattice's rows")

    whole(p.period, "wall.pattern.period")
    whole(p.depth, "wall.pattern.depth")
    if not p.width < p.period:
        raise SceneError(f"'wall.pattern.width' = {p.width!r} must be less than the period "
                         f"{p.period!r}")
    whole(p.period - p.width, "wall.pattern.width", 2 * dx,
          "2 spacings less than the period (the window is centred)")
    for b in patterned_axes(scene):
        L = scene.box[b]
        k = L / p.period
        if abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise SceneError(f"'wall.pattern.period' = {p.period!r} must divide the box length "
                             f"{L:g} along {'xyz'[b]}")
    from pyworkflow.physics.walls import axis

    a = axis(scene)
    if not p.depth <= 0.5 * scene.box[a] - 2 * scene.fluid.width:
        raise SceneError(f"'wall.pattern.depth' = {p.depth!r} leaves no room above the pattern "
                         f"(at most half the box height {scene.box[a]:g} less two interface "
                         f"widths)")
    rc = pa.rc
    gap, solid = (p.width, p.period - p.width) if p.kind == "grooves" else (p.period - p.width, p.width)
    what = ("the grooves", "the solid between them") if p.kind == "grooves" else \
        ("the gaps between the pillars", "the pillars")
    if gap < rc - 1e-9:
        raise SceneError(f"'wall.pattern.width' = {p.width!r}: {what[0]} ({gap:g} wide) must be at "
                         f"least the cutoff {rc:.6g} wide (the mirror images of a face reach a "
                         f"cutoff into the fluid)")
    if solid < 2 * rc - 1e-9:
        raise SceneError(f"'wall.pattern.width' = {p.width!r}: {what[1]} ({solid:g} wide) must be at "
                         f"least two cutoffs {2 * rc:.6g} wide (each face's mirror images fill a "
                         f"cutoff of the solid)")
    fl = scene.fluid
    cassie, wenzel = film_levels(scene)
    if not wenzel > float(p.depth) + fl.width:
        raise SceneError(f"'fluid.rho_mean' = {fl.rho_mean!r}: the liquid does not fill the "
                         f"grooves with a film above them (the Wenzel film would end at "
                         f"{wenzel:.3g}, the pattern's top is {p.depth:g}); raise fluid.rho_mean")
    if not cassie < scene.box[a] - 2 * fl.width:
        raise SceneError(f"'fluid.rho_mean' = {fl.rho_mean!r}: the liquid film above the pattern "
                         f"would reach {cassie:.3g}, within two interface widths of the upper "
                         f"wall at {scene.box[a]:g}; lower fluid.rho_mean or raise the box")


def _check_dynamics(dy):
    _int(dy.steps, "dynamics.steps", minimum=1)
    _num(dy.dt, "dynamics.dt", positive=True)
    _int(dy.seed, "dynamics.seed", minimum=1, maximum=INT_MAX)
    _int(dy.thermo_every, "dynamics.thermo_every", minimum=1, maximum=INT_MAX)
    _int(dy.dump_every, "dynamics.dump_every", minimum=1, maximum=INT_MAX)
    _choice(dy.initial, "dynamics.initial", C.allowed(C.Initial))
    _num(dy.blowup_tol, "dynamics.blowup_tol", positive=True)


def _fluid_model(fl):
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


def check_path(s):
    """Physical sanity of the path problem (raises SceneError naming the key):
    a metastable uniform vapor, a droplet that survives in the box, an initial droplet
    that fits and is not below the critical radius.  Dynamics runs do not need it.
    A patterned wall's path goes from the Cassie to the Wenzel state, whose films
    :func:`validate` checked (any mean density that makes both films)."""
    if s.wall is not None and s.wall.pattern is not None:
        check_feasible(s)
        return s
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
    sm = s
    if s.wall is not None:  # the mirror picture: the nucleus on the wall is half of this one's
        from pyworkflow.physics.walls import mirrored

        sm = mirrored(s)
    try:
        win = droplet_window(sm)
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
        if s.wall is not None:
            from pyworkflow.physics.walls import cap_radius

            R = cap_radius(s, R)
    else:
        R, key, val = float(pa.droplet_radius), "path.droplet_radius", pa.droplet_radius
        if R < CRITICAL_FRACTION * win["R_star"]:
            raise SceneError(
                f"'path.droplet_radius' = {pa.droplet_radius!r} is below the critical radius "
                f"(about {win['R_star']:.3g} by classical nucleation theory): the initial "
                f"droplet would dissolve; use at least {win['R_star']:.3g} (or \"auto\")")
    if s.wall is not None:
        _check_cap(s, R, w, key, val, box)
    elif 2 * (R + w) >= min(s.box):
        raise SceneError(
            f"'{key}' = {val!r}: "
            f"the initial droplet (radius {R:.3g} and interface width {w:.3g}) does not fit "
            f"in the {box}: it would touch its periodic images")
    check_feasible(s)
    return s


def _check_cap(s, R, w, key, val, box):
    """The initial sessile cap (radius R, contact angle theta, on the lower wall) and its
    interface fit between the walls and in the lateral box."""
    from pyworkflow.physics.walls import axis

    a = axis(s)
    from pyworkflow.physics.walls import _angle

    th = math.radians(_angle(s))
    height = R * (1.0 - math.cos(th)) + w
    width = 2.0 * (R * (math.sin(th) if th < math.pi / 2 else 1.0) + w)
    lateral = min(L for i, L in enumerate(s.box) if i != a)
    if height >= s.box[a] or width >= lateral:
        raise SceneError(
            f"'{key}' = {val!r}: the initial sessile droplet (cap radius {R:.3g}, height "
            f"{height:.3g} and width {width:.3g} with its interface) does not fit in the {box} "
            f"with walls normal to {s.wall.normal}")


def _hand_set(value) -> bool:
    """A key given as a number (not "auto", not a boolean)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_feasible(s) -> None:
    """The numbers the path run will compute with are usable (SceneError naming the key):
    a vapor of positive density, a subsonic forcing, hand-set method keys within
    HAND_SET_MAX of their scale (the penalty, the background pressure, the metric
    weight).  ``check`` and ``path`` both run it, so what check accepts, path can run."""
    import numpy as np

    fl, p, pa = s.fluid, s.particles, s.path
    if not fl.rho_v > 0:
        raise SceneError(f"'fluid.rho_v' = {fl.rho_v!r}: the path needs a vapor of positive "
                         f"density (the droplet endpoint's vapor cells hold positive masses, and "
                         f"the grid-scale penalty and the pressure term p/rho^2 have no value at "
                         f"rho = 0); use rho_v > 0")
    rho = np.linspace(fl.rho_v, fl.rho_l, 201)
    f2 = float(np.max(np.abs(fl.d2f(rho))))  # energy x volume / mass^2: the penalty's unit
    if _hand_set(p.stabilize):
        from pyworkflow.physics.stabilize import SAFETY, required_penalty

        scale = max(SAFETY * required_penalty(s, background=False), f2)
        if p.stabilize > HAND_SET_MAX * scale:
            raise SceneError(f"'particles.stabilize' = {p.stabilize!r} is {p.stabilize / scale:.3g} "
                             f"times its scale {scale:.4g} (max |f''| on [rho_v, rho_l], or the "
                             f"penalty that stabilizes every grid-scale mode): the explicit step "
                             f"shrinks as 1/eps and the string cannot move; use \"auto\" or at "
                             f"most {HAND_SET_MAX * scale:.4g}")
    if _hand_set(fl.p_background):
        scale = fl.rho_l ** 2 * f2  # rho^2 f'': the bulk modulus
        if fl.p_background > HAND_SET_MAX * scale:
            raise SceneError(f"'fluid.p_background' = {fl.p_background!r} is "
                             f"{fl.p_background / scale:.3g} times the bulk modulus rho_l^2 max f'' "
                             f"= {scale:.4g}: its stiffness swamps the free energy's and the "
                             f"string does not converge; use \"auto\" (the pressure floor) or at "
                             f"most {HAND_SET_MAX * scale:.4g}")
    if _hand_set(pa.momentum_weight):
        from pyworkflow.config.plan import natural_momentum_weight

        nat = natural_momentum_weight(fl)
        ratio = pa.momentum_weight / nat
        if not 1 / HAND_SET_MAX <= ratio <= HAND_SET_MAX:
            raise SceneError(f"'path.momentum_weight' = {pa.momentum_weight!r} is {ratio:.3g} "
                             f"times its natural value 1/(rho_mean f''(rho_mean)) = {nat:.4g}: the "
                             f"string metric then sees only the masses or only the momenta "
                             f"(DESIGN.md §3 (ii): 34 x stalls, 3.4 x cuts the corner); use \"auto\" "
                             f"or a value within {HAND_SET_MAX:g} x of it")
    if s.shear is not None:
        _check_mach(s)


def _check_mach(s) -> None:
    """The Stokes flow of the forcing (uniform rho_mean, eta(rho_mean)) is subsonic."""
    import numpy as np

    from pyworkflow.physics import shear as SH
    from pyworkflow.physics.models import eta_of

    fl, sh = s.fluid, s.shear
    y = np.linspace(0.0, s.box[1], 257)
    with np.errstate(all="ignore"):
        u, _, _ = SH.stokes_profile(y, s.box[0], s.box[1], fl.rho_mean,
                                    float(eta_of(fl, fl.rho_mean)), sh.c, sh.nx, sh.eps1, sh.eps2)
        U = float(np.max(np.abs(u)))
    cs = math.sqrt(max(fl.rho_mean * fl.d2f(fl.rho_mean), 0.0))
    if not (math.isfinite(U) and U < MACH_MAX * cs):
        cmax = abs(sh.c) * MACH_MAX * cs / U if U > 0 and math.isfinite(U) else float("nan")
        raise SceneError(f"'shear.c' = {sh.c!r}: the forcing's Stokes flow would reach "
                         f"{U:.3g} (length/time), {U / cs if cs > 0 else float('inf'):.3g} times the "
                         f"vapor's sound speed {cs:.3g}: a supersonic flow, outside the method's "
                         f"small-forcing regime (shear-2d's c = 0.05: Mach 0.06); use |c| below "
                         f"{cmax:.3g}")
