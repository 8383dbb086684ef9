"""Evaluate sph/korteweg on a configuration under any number of MPI ranks.

Usage: mpirun -np N python mpi_eval.py IN.npz OUT.npz
IN.npz holds box, x, m, v (optionally types) and the pair settings as a JSON string
(optionally with "coeffs", extra pair_coeff lines); rank 0 writes
energy, forces, split parts, per-atom energies and pressure to OUT.npz.
"""

import json
import sys

import numpy as np

from pyworkflow.lammps.session import PairSettings, ParticleSystem


def main(inp, out):
    d = np.load(inp)
    settings = json.loads(str(d["settings"]))
    newton = settings.pop("newton")
    coeffs = tuple(settings.pop("coeffs", ()))  # extra pair_coeff lines (walls)
    types = d["types"] if "types" in d.files else None
    pair = PairSettings(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in settings.items()})
    s = ParticleSystem(tuple(d["box"]), d["x"], d["m"], pair, velocities=d["v"], newton=newton,
                       types=types, coeffs=coeffs)
    s.evaluate()
    res = dict(
        energy=s.energy(),
        pressure=s.pressure(),
        f=s.forces(),
        pe_atom=s.peratom_energy(),
        rho=s.density(),
        nprocs=s.lmp.extract_setting("world_size"),
    )
    if pair.split:
        fc, ff, mu = s.split_forces()
        res.update(fc=fc, ff=ff, mu=mu)
    if s.lmp.extract_setting("world_rank") == 0:
        np.savez(out, **res)
    s.close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
