"""The allowed values of the scene's choice keys, as string enums.

Each enum member equals its TOML string (``StringStepper.ANDERSON == "anderson"``), so
a resolved :class:`pyworkflow.config.plan.Plan` compares with the scene's text;
:func:`pyworkflow.config.checks.validate` takes the allowed values from here
(:func:`allowed`), in the order of the enum (the order its messages list them).
"""

from __future__ import annotations

from enum import StrEnum

AUTO = "auto"  # the value of a key that the plan resolves (pyworkflow.config.plan.resolve)


class StringStepper(StrEnum):
    """``path.stepper``: the update of the string (pyworkflow.path.stepper)."""

    EXPLICIT = "explicit"
    ANDERSON = "anderson"


class RelaxStepper(StrEnum):
    """``path.relax_stepper``: the endpoint relaxation (pyworkflow.path.relaxation)."""

    EXPLICIT = "explicit"
    ANDERSON = "anderson"
    MINIMIZE = "minimize"


class Force(StrEnum):
    """``path.force``: the conservative force of the flow (pyworkflow.fixedpos.flow)."""

    PARTICLE = "particle"
    CHEMICAL = "chemical"


class Method(StrEnum):
    """``path.method``: what the path is (DESIGN.md §6, §8): the seed's recipe, the string
    of pyworkflow.path.pathstring, or the minimum action path of the Freidlin-Wentzell
    action, pyworkflow.path.mam on the string's path."""

    STRING = "string"
    GMAM = "gmam"


class Update(StrEnum):
    """``path.update``: the string's update (pyworkflow.path.pathstring); before 0.8 it
    was spelled ``path.method``, which still accepts these two values."""

    PROJECTED = "projected"
    SIMPLIFIED = "simplified"


class Tangent(StrEnum):
    """``path.tangent``."""

    UPWIND = "upwind"
    CENTERED = "centered"


class Reparam(StrEnum):
    """``path.reparam``: the arc-length interpolation."""

    LINEAR = "linear"
    CUBIC = "cubic"


class EngineKind(StrEnum):
    """``path.engine``: what evaluates the images: LAMMPS (pyworkflow.lammps.engine), all
    of a rank's images in one run or one run per image, or the batched JAX engine
    (pyworkflow.arrays.engine)."""

    MULTI_IMAGE = "multi-image"
    PER_IMAGE = "per-image"
    ARRAY = "array"


class Device(StrEnum):
    """``path.device``: where the array engine runs ("auto": a GPU when JAX sees one,
    else the CPU; pyworkflow.arrays.engine.resolve_device)."""

    AUTO = "auto"
    CPU = "cpu"
    GPU = "gpu"


class Lattice(StrEnum):
    """``particles.lattice``."""

    SQUARE = "square"
    HEX = "hex"


class KernelKind(StrEnum):
    """``particles.kernel`` (pyworkflow.physics.kernel)."""

    GAUSSIAN = "gaussian"
    TAPERED = "tapered"


class Initial(StrEnum):
    """``dynamics.initial``: the initial state of a dynamics run."""

    DROPLET = "droplet"
    UNIFORM = "uniform"


def allowed(enum, auto: bool = False) -> tuple:
    """The TOML strings of ``enum`` (with "auto" first when the key takes it)."""
    return ((AUTO,) if auto else ()) + tuple(m.value for m in enum)
