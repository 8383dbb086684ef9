"""The set-up of a path problem: lattice, Voronoi geometry, LAMMPS engine, flow and the
scene's plan; the one choice that needs them, the measured step of ``path.dt = "auto"``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pyworkflow.config.plan import Plan, resolve
from pyworkflow.config.scene import Scene
from pyworkflow.errors import UserError
from pyworkflow.fixedpos.flow import Flow
from pyworkflow.fixedpos.remap import Geometry
from pyworkflow.arrays.engine import make_engine
from pyworkflow.lammps.engine import FixedEngine
from pyworkflow.runtime.parallel import world
from pyworkflow.runtime.progress import say


@dataclass
class Setup:
    """What one scene's path needs, built once: ``scene`` (as given), ``plan`` (its
    :class:`pyworkflow.config.plan.Plan`, ``dt`` filled in once measured), the
    ``geometry``, the LAMMPS ``engine``, the ``flow``, the particle ``positions`` (N, d)
    and ``dt_limit`` (the :class:`pyworkflow.fixedpos.timestep.StepLimit` measured for
    path.dt = "auto", or None)."""

    scene: Scene
    geometry: Geometry
    engine: FixedEngine
    flow: Flow
    positions: np.ndarray
    plan: Plan
    dt_limit: object = None

    def close(self):
        self.engine.close()


def setup(scene: Scene) -> Setup:
    """Positions, the Voronoi operators and the LAMMPS engine of ``scene`` (its plan's
    penalty, metric weight and force; under mpirun each rank builds its own, and a
    failure on any rank is raised on every rank:
    :meth:`pyworkflow.runtime.parallel.Context.agreed`)."""
    plan = resolve(scene)
    g = Geometry.from_scene(scene)
    x = g.positions
    eng = world().agreed(make_engine, plan.apply(scene), x)
    return Setup(scene, g, eng, Flow(g, eng, plan.momentum_weight, plan.force), x, plan)


def wall_plan(plan: Plan, scene: Scene) -> Plan:
    """``plan`` with the wall's eps_w and the continuum's angle at it
    (:func:`pyworkflow.continuum.wall.wetting`); ``plan`` itself without [wall]."""
    if scene.wall is None:
        return plan
    from pyworkflow.continuum.wall import wetting

    eps, theta = wetting(scene)
    how = (f"set in the scene; the continuum's Young angle there: {theta:.4f} degrees"
           if scene.wall.eps_w is not None else
           f"the continuum's Young map: {theta:.4f} degrees for wall.contact_angle = "
           f"{scene.wall.contact_angle:g}")
    return plan.with_wall(eps, theta, how)


def planned(su: Setup, scene: Scene | None = None, quiet: bool = True) -> tuple:
    """(plan, resolved scene) of ``scene`` (default: the set-up's) on this set-up: the
    plan of :func:`pyworkflow.config.plan.resolve` with path.dt measured when "auto"
    (:func:`measure_dt`; said unless ``quiet``), and the scene with the plan written in
    (:meth:`Plan.apply`)."""
    sc = su.scene if scene is None else scene
    plan = wall_plan(resolve(sc), sc)
    if plan.dt is None:
        plan = measure_dt(su, plan, sc, quiet)
    return plan, plan.apply(sc)


def measure_dt(su: Setup, plan: Plan, sc: Scene, quiet: bool = True) -> Plan:
    """``plan`` with the step of path.dt = "auto": :func:`pyworkflow.fixedpos.timestep.stable_dt`
    at endpoint B's initial state (measured once per set-up, ``su.dt_limit``)."""
    from pyworkflow.fixedpos import timestep
    from pyworkflow.path import endpoints

    lim = su.dt_limit
    if lim is None:
        _, B = endpoints.for_plan(plan)
        m0, P0 = B.initial(plan.apply(sc), su.geometry)
        try:
            lim = su.dt_limit = timestep.stable_dt(su.flow, sc.fluid, m0, P0)
        except ValueError as e:
            raise UserError(f"'path.dt' = \"auto\": {e}") from None
        if not quiet:
            f = timestep.SAFETY if lim.kind == "fast modes" else timestep.SAFETY_WAVE
            say(f"path.dt = {lim.dt:.4g} (auto: {f:g} x the explicit stability limit "
                f"{lim.limit:.4g} of the {lim.kind}; {lim.evaluations} image evaluations)")
    f = timestep.SAFETY if lim.kind == "fast modes" else timestep.SAFETY_WAVE
    return plan.with_dt(lim.dt, f"auto: {f:g} x the measured explicit stability limit "
                                f"{lim.limit:.4g} of the {lim.kind}")


def resolve_dt(su: Setup, sc: Scene, quiet: bool = True) -> Scene:
    """``sc`` with path.dt = "auto" replaced by the measured step (:func:`measure_dt`),
    or ``sc`` itself when path.dt is a number."""
    if sc.path.dt != "auto":
        return sc
    plan = measure_dt(su, resolve(sc), sc, quiet)
    return replace(sc, path=replace(sc.path, dt=plan.dt))


def same_problem(a: Scene, b: Scene) -> bool:
    """Whether two scenes share box, fluid and particles (one set-up serves both)."""
    return (a.box == b.box and a.particles == b.particles and a.fluid == b.fluid
            and a.dimension == b.dimension)
