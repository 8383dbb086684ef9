"""Memory and time estimates of a scene, checked before anything is allocated.

The model counts what dominates (measured peak resident memory on this project's
machine: 67 MB for droplet-2d-small, 424 MB for droplet-2d, 1.65 GB for
droplet-3d-small above the 95 MB of the interpreter and libraries; the model gives
84 MB, 530 MB and 2.2 GB, i.e. it errs on the safe side by about 30 %):

* N particles (lattice count), Nq = N q^d quadrature points (``particles.quadrature``);
* n_c = (N/V) |ball(r_c)|: particles within the cutoff of a point;
* the Voronoi operators: about nnz = Nq n_c kernel entries, (40 (d+1) + 10) bytes each
  with the temporaries of their construction (:class:`pyworkflow.fixedpos.remap.Geometry`);
* the string: K images of (1 + d) N doubles, 16 copies (state, rates, forces,
  reparametrization, checkpoint);
* LAMMPS and the interpreter: 150 MB.

Time: one force evaluation costs about 2.5e-8 s per particle and neighbour
(measured: 0.94 us per particle in 2D, 4.8 us in 3D at n_c = 41 and 195), one string
iteration K - 2 of them plus the remap.

:func:`require` raises :class:`pyworkflow.errors.UserError` naming the key to change
when the estimate exceeds the memory available now (``MemAvailable`` of
``/proc/meminfo``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pyworkflow.errors import UserError

BASE_BYTES = 150e6
BYTES_PER_NNZ = {2: 130.0, 3: 170.0}
IMAGE_COPIES = 16
SECONDS_PER_PAIR = 2.5e-8


@dataclass
class Estimate:
    particles: int
    quadrature_points: float
    neighbours: float  # particles within the cutoff of a point
    images: int
    geometry_bytes: float
    image_bytes: float
    total_bytes: float
    seconds_per_evaluation: float  # one image
    seconds_per_iteration: float  # one string iteration

    def describe(self) -> str:
        return (f"{self.particles} particles, {self.quadrature_points:.3g} quadrature points, "
                f"{self.neighbours:.3g} neighbours within the cutoff; memory about "
                f"{gb(self.total_bytes)} (operators {gb(self.geometry_bytes)}, {self.images} "
                f"image{'s' if self.images != 1 else ''} {gb(self.image_bytes)})")


def gb(b: float) -> str:
    if b >= 1e9:
        return f"{b / 1e9:.3g} GB"
    return f"{b / 1e6:.3g} MB"


def estimate(scene, images: int | None = None) -> Estimate:
    """Estimate of a scene (``images``: default ``path.images``; 1 for dynamics)."""
    from pyworkflow.config.scene import particle_count

    d = scene.dimension
    pa = scene.particles
    K = int(scene.path.images if images is None else images)
    N = particle_count(scene)
    V = float(math.prod(scene.box))
    nq = float(math.prod(max(1, round(L * pa.quadrature / pa.spacing)) for L in scene.box))
    ball = math.pi * pa.rc**2 if d == 2 else 4.0 / 3.0 * math.pi * pa.rc**3
    nc = N / V * ball
    geo = nq * nc * BYTES_PER_NNZ[d]
    img = float(K) * (1 + d) * N * 8.0 * IMAGE_COPIES
    per_eval = SECONDS_PER_PAIR * N * max(nc, 1.0)
    return Estimate(N, nq, nc, K, geo, img, BASE_BYTES + geo + img, per_eval,
                    max(K - 2, 1) * per_eval * 1.2)


def available_bytes() -> float | None:
    """MemAvailable of /proc/meminfo (bytes), None where it cannot be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def require(scene, images: int | None = None, what: str = "path") -> Estimate:
    """The estimate, or a UserError when it exceeds the memory available now."""
    e = estimate(scene, images)
    avail = available_bytes()
    if avail is not None and e.total_bytes > avail:
        if e.image_bytes > e.geometry_bytes and what == "path":
            fix = "lower 'path.images'"
        else:
            fix = ("shrink 'box', raise 'particles.spacing', or lower 'particles.quadrature' "
                   "or 'particles.sigma'")
        raise UserError(f"the {what} needs about {gb(e.total_bytes)} of memory (operators "
                        f"{gb(e.geometry_bytes)} for {e.particles} particles and "
                        f"{e.quadrature_points:.3g} quadrature points, {e.images} image"
                        f"{'s' if e.images != 1 else ''} {gb(e.image_bytes)}), more than the "
                        f"{gb(avail)} available on this machine: {fix}")
    return e
