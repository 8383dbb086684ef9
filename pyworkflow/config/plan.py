"""The plan of a scene: every automatic choice of the path method decided in one place.

:func:`resolve` turns a validated :class:`pyworkflow.config.scene.Scene` into a frozen
:class:`Plan` (stepper, endpoint relaxation, force, engine, metric weight, droplet
radius, grid-scale penalty, background pressure, step sizes).  ``check`` prints it
(:meth:`Plan.lines`), the path file stores it (attribute ``plan``, JSON of
:meth:`Plan.to_dict`) and :meth:`Plan.apply` gives the scene with every "auto" replaced
by the plan's value, which is what the lower layers read.  One choice needs the LAMMPS
engine: ``path.dt = "auto"`` is the measured explicit stability limit
(:func:`pyworkflow.fixedpos.timestep.stable_dt`), set with :meth:`Plan.with_dt` once the
set-up has measured it (``dt`` is None until then).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace

from pyworkflow.config.choices import AUTO, EngineKind, Force, RelaxStepper, StringStepper

PATIENCE_MIN = 500  # endpoint relaxation: the smallest plateau window (iterations)
PATIENCE_CROSSINGS = 4  # ... and at least this many sound crossings of the box


@dataclass(frozen=True)
class Plan:
    """The resolved method of one scene.

    ``stepper``, ``relax_stepper``, ``force``, ``engine``: enums of
    :mod:`pyworkflow.config.choices`; ``endpoints``: the kinds (A, B)
    (:data:`pyworkflow.path.endpoints.KINDS`); ``momentum_weight`` lambda of the string
    metric |d rho|^2 + lambda |d m|^2 (DESIGN.md §3);
    ``droplet_radius`` of B's initial droplet (length); ``stabilize`` the pair style's
    grid-scale penalty eps (energy x volume / mass^2); ``p_background`` P0 (pressure);
    ``dt`` the string's pseudo-time step (time; None until measured), ``relax_dt`` the
    endpoint relaxation's (None: ``dt``), ``relax_patience`` its plateau window
    (iterations; None: from the step, :meth:`patience`); ``box_length`` (largest box
    side) and ``sound_speed`` (sqrt(rho f'') at rho_mean) for it;
    ``auto``: the scene keys that were "auto"; ``why``: (key, how it was decided) pairs.
    """

    stepper: StringStepper
    relax_stepper: RelaxStepper
    force: Force
    engine: EngineKind
    endpoints: tuple
    momentum_weight: float
    droplet_radius: float
    stabilize: float
    p_background: float
    dt: float | None
    relax_dt: float | None
    relax_patience: int | None
    box_length: float
    sound_speed: float
    auto: frozenset
    why: tuple
    wall_eps: float | None = None  # eps_w of the pair style's wall model ([wall] scenes only)
    wall_angle: float | None = None  # the Young angle (degrees) the continuum realizes at it

    # -- derived values ---------------------------------------------------------------

    @property
    def relax_step(self) -> float | None:
        """The step of the endpoint relaxation (time): ``relax_dt``, else ``dt``."""
        return self.dt if self.relax_dt is None else self.relax_dt

    def patience(self, dt: float) -> int:
        """Iterations without a 1 % gain before an endpoint relaxation at step ``dt``
        counts as stalled: ``path.relax_patience``, or at least PATIENCE_MIN and
        PATIENCE_CROSSINGS sound crossings of the box (acoustic rebounds make |b| rise
        for about a crossing time in large boxes)."""
        if self.relax_patience is not None:
            return int(self.relax_patience)
        return max(PATIENCE_MIN, int(math.ceil(PATIENCE_CROSSINGS * self.box_length
                                               / (self.sound_speed * dt))))

    def is_auto(self, key: str) -> bool:
        """Whether scene key ``key`` (e.g. "path.dt") was "auto"."""
        return key in self.auto

    # -- changes the run makes --------------------------------------------------------

    def with_dt(self, dt: float, how: str) -> "Plan":
        """The plan with the measured string step ``dt`` (time), decided as ``how``."""
        why = tuple((k, v) for k, v in self.why if k != "path.dt") + (("path.dt", how),)
        return replace(self, dt=float(dt), why=why)

    def with_wall(self, eps_w: float, angle: float, how: str) -> "Plan":
        """The plan with the wall's eps_w of ``pair_coeff 1 2 wall`` and the continuum's
        Young angle at it (degrees), decided as ``how``; the callers below config compute
        them (:func:`pyworkflow.continuum.wall.wetting`: the set-up, ``check``)."""
        why = tuple((k, v) for k, v in self.why if k != "wall.eps_w") + (("wall.eps_w", how),)
        return replace(self, wall_eps=float(eps_w), wall_angle=float(angle), why=why)

    def with_stabilize(self, eps: float) -> "Plan":
        """The plan with the penalty the endpoint minimization raised to."""
        return replace(self, stabilize=float(eps))

    def apply(self, scene):
        """``scene`` with every resolved key written in: path.stepper, relax_stepper,
        momentum_weight, droplet_radius, dt (once known), particles.stabilize,
        fluid.p_background; path.relax_dt and relax_patience keep "auto" (the plan's
        ``relax_step`` and :meth:`patience` decide them).  ``scene.source`` (the text) is
        unchanged."""
        pa = scene.path
        kw = dict(stepper=self.stepper, relax_stepper=self.relax_stepper,
                  momentum_weight=self.momentum_weight, droplet_radius=self.droplet_radius)
        if self.dt is not None:
            kw.update(dt=self.dt)
        return replace(scene, path=replace(pa, **kw),
                       particles=replace(scene.particles, stabilize=self.stabilize),
                       fluid=replace(scene.fluid, p_background=self.p_background))

    # -- storage and display ----------------------------------------------------------

    def to_dict(self) -> dict:
        d = asdict(self)
        d["auto"] = sorted(self.auto)
        d["why"] = [list(p) for p in self.why]
        d["endpoints"] = list(self.endpoints)
        for k in ("stepper", "relax_stepper", "force", "engine"):
            d[k] = str(d[k])
        for k in ("wall_eps", "wall_angle"):  # scenes without [wall]: the plan as before
            if d[k] is None:
                del d[k]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        d = dict(d)
        d["stepper"] = StringStepper(d["stepper"])
        d["relax_stepper"] = RelaxStepper(d["relax_stepper"])
        d["force"] = Force(d["force"])
        d["engine"] = EngineKind(d["engine"])
        d["endpoints"] = tuple(d["endpoints"])
        d["auto"] = frozenset(d["auto"])
        d["why"] = tuple(tuple(p) for p in d["why"])
        return cls(**d)

    def lines(self) -> list:
        """One line per decision, for ``check``: key = value (how)."""
        val = {"path.stepper": self.stepper, "path.relax_stepper": self.relax_stepper,
               "path.force": self.force, "path.engine": self.engine,
               "path.momentum_weight": f"{self.momentum_weight:.6g}",
               "path.droplet_radius": f"{self.droplet_radius:.6g}",
               "particles.stabilize": f"{self.stabilize:.6g}",
               "fluid.p_background": f"{self.p_background:.6g}",
               "path.dt": "measured at set-up" if self.dt is None else f"{self.dt:.6g}",
               "path.relax_dt": "path.dt" if self.relax_dt is None else f"{self.relax_dt:.6g}",
               "path.relax_patience": ("from the step" if self.relax_patience is None
                                       else str(self.relax_patience))}
        if self.wall_eps is not None:
            val["wall.eps_w"] = f"{self.wall_eps:.6g}"
        how = dict(self.why)
        return [f"{k} = {v}" + (f" ({how[k]})" if k in how else "") for k, v in val.items()]


def stepper_of(scene) -> tuple:
    """(path.stepper resolved, how): "auto" is Anderson, explicit with a [shear] table."""
    if scene.path.stepper != AUTO:
        return StringStepper(scene.path.stepper), "set in the scene"
    if scene.shear is not None:
        # the driven system's string has a boundary layer at III (DESIGN.md §4) on which
        # the accelerated iteration wanders: measured 2,565 iterations instead of 908 and
        # a barrier 4.5 % off on shear-2d
        return StringStepper.EXPLICIT, "auto: explicit with a [shear] table"
    return StringStepper.ANDERSON, "auto: Anderson acceleration (3.4x fewer iterations, measured)"


def relax_stepper_of(scene) -> tuple:
    """(path.relax_stepper resolved, how): "auto" minimizes F_h with the chemical force
    and no [shear], else the explicit flow."""
    if scene.path.relax_stepper != AUTO:
        return RelaxStepper(scene.path.relax_stepper), "set in the scene"
    if scene.path.force == Force.CHEMICAL and scene.shear is None:
        return RelaxStepper.MINIMIZE, "auto: endpoints at rest are minima of F_h (chemical force)"
    why = "sheared endpoints are no minima" if scene.shear is not None else "particle force"
    return RelaxStepper.EXPLICIT, f"auto: the downhill flow ({why})"


def momentum_weight_of(scene) -> tuple:
    """(lambda of the string metric, how): "auto" is 1/(rho_mean f''(rho_mean)) when
    positive, else 0.1."""
    w = scene.path.momentum_weight
    if w != AUTO:
        return float(w), "set in the scene"
    lam = natural_momentum_weight(scene.fluid)
    if scene.fluid.d2f(scene.fluid.rho_mean) > 0:
        return lam, "auto: 1/(rho_mean f''(rho_mean))"
    return lam, "auto: 0.1 (f''(rho_mean) <= 0)"


def natural_momentum_weight(fl) -> float:
    """1/(rho_mean f''(rho_mean)) of a [fluid] table when positive (DESIGN.md §3 (ii):
    the prototype's best value is near it), else 0.1."""
    d2 = fl.d2f(fl.rho_mean)
    return 1.0 / (fl.rho_mean * d2) if d2 > 0 else 0.1


def droplet_radius_of(scene) -> tuple:
    """(radius of B's initial droplet (length), how): "auto" is the radius of a droplet at
    rho_l that holds all the mass above rho_v."""
    if scene.path.droplet_radius != AUTO:
        return float(scene.path.droplet_radius), "set in the scene"
    from pyworkflow.physics.shapes import mass_balance_radius

    fl = scene.fluid
    if scene.wall is not None:
        from pyworkflow.physics.walls import cap_radius

        R = mass_balance_radius(fl.rho_mean, fl.rho_v, fl.rho_l, 2 * scene.volume, scene.dimension)
        return cap_radius(scene, R), ("auto: the cap at the contact angle that holds the liquid "
                                      "of the mass-balance half droplet")
    R = mass_balance_radius(fl.rho_mean, fl.rho_v, fl.rho_l, scene.volume, scene.dimension)
    return R, "auto: the mass-balance radius of a droplet at rho_l"


def stabilize_of(scene) -> tuple:
    """(eps of the pair style's grid-scale penalty, how): "auto" is
    :func:`pyworkflow.physics.stabilize.auto_penalty`."""
    v = scene.particles.stabilize
    if v != AUTO:
        return float(v), "set in the scene"
    from pyworkflow.physics.stabilize import SAFETY, auto_penalty

    return auto_penalty(scene), (f"auto: {SAFETY:g} x the smallest eps that keeps every "
                                 f"grid-scale mass mode of the uniform state stable")


def p_background_of(fl) -> tuple:
    """(P0 of the pair style (pressure), how) of a [fluid] table."""
    if fl.p_background != AUTO:
        return float(fl.p_background), "set in the scene"
    # the pressure floor -min (p - omega) on [rho_v, rho_l] (0 where it is >= 0), with
    # a 10 % margin (pyworkflow.physics.models.Model.pressure_floor)
    return 1.1 * fl.free_energy.pressure_floor(), "auto: 1.1 x the model's pressure floor"


def resolve(scene) -> Plan:
    """The plan of a validated scene (no LAMMPS: ``dt`` stays None when path.dt is
    "auto"; the set-up measures it, :meth:`Plan.with_dt`)."""
    pa, fl = scene.path, scene.fluid
    stepper, w_stepper = stepper_of(scene)
    relax, w_relax = relax_stepper_of(scene)
    lam, w_lam = momentum_weight_of(scene)
    R, w_R = droplet_radius_of(scene)
    eps, w_eps = stabilize_of(scene)
    p0, w_p0 = p_background_of(scene.fluid)
    ends = (("sheared-vapor", "sheared-droplet") if scene.shear is not None
            else ("vapor", "droplet"))
    keys = {"path.stepper": pa.stepper, "path.relax_stepper": pa.relax_stepper,
            "path.momentum_weight": pa.momentum_weight, "path.droplet_radius": pa.droplet_radius,
            "particles.stabilize": scene.particles.stabilize, "fluid.p_background": fl.p_background,
            "path.dt": pa.dt, "path.relax_dt": pa.relax_dt, "path.relax_patience": pa.relax_patience}
    auto = frozenset(k for k, v in keys.items() if v == AUTO)
    why = (("path.stepper", w_stepper), ("path.relax_stepper", w_relax),
           ("path.momentum_weight", w_lam), ("path.droplet_radius", w_R),
           ("particles.stabilize", w_eps), ("fluid.p_background", w_p0))
    if scene.wall is not None:
        ends = (("cassie", "wenzel") if scene.wall.pattern is not None
                else ("vapor", "sessile-droplet"))
    if pa.dt == AUTO:
        why += (("path.dt", "auto: 0.75 x the explicit stability limit, measured at set-up"),)
    if pa.relax_patience == AUTO:
        why += (("path.relax_patience", f"auto: max({PATIENCE_MIN}, {PATIENCE_CROSSINGS} sound "
                                        f"crossings of the box at the relaxation step)"),)
    return Plan(
        stepper=stepper, relax_stepper=relax, force=Force(pa.force), engine=EngineKind(pa.engine),
        endpoints=ends, momentum_weight=lam, droplet_radius=R, stabilize=eps, p_background=p0,
        dt=None if pa.dt == AUTO else float(pa.dt),
        relax_dt=None if pa.relax_dt == AUTO else float(pa.relax_dt),
        relax_patience=None if pa.relax_patience == AUTO else int(pa.relax_patience),
        box_length=float(max(scene.box)),
        sound_speed=math.sqrt(max(fl.rho_mean * fl.d2f(fl.rho_mean), 1e-12)),
        auto=auto, why=why)
