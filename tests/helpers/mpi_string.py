"""Iterate a string of the tiny scene under any number of MPI ranks (or none).

Usage: [mpirun -np N] python mpi_string.py OUT.npz ITERS [KEY=VALUE ...]
KEY=VALUE: [path] keys of the tiny scene (TOML literals, e.g. reparam='"cubic"' update='"projected"').  The
string is the linear one between the unrelaxed endpoints with its interior images
pushed towards A (uneven spacing, so that the first reparametrizations take images
from beyond their neighbours), iterated by pyworkflow.path.driver.advance with the scene's
stepper; halfway the stepper's state is written as a checkpoint would and read back
into a fresh stepper.  Rank 0 writes M, P, the residuals and the saddle indices to
OUT.npz.
"""

import faulthandler
import sys
faulthandler.dump_traceback_later(150, exit=True)  # a deadlock shows its stacks

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0] + "/..")

from conftest import tiny_scene  # noqa: E402

from pyworkflow.path import driver, endpoints
from pyworkflow.runtime import parallel  # noqa: E402
from pyworkflow.path.pathstring import PathString, linear_string  # noqa: E402


def main(out, iters, keys):
    sc = tiny_scene(**keys)
    su = driver.setup(sc)
    try:
        sc = driver.resolve_dt(su, sc)
        A, B = endpoints.for_scene(sc)
        (mA, PA), (mB, PB) = A.initial(sc, su.geometry), B.initial(sc, su.geometry)
        M, P = linear_string(mA, PA, mB, PB, sc.path.images)
        t = np.linspace(0.0, 1.0, sc.path.images) ** 3  # uneven: crowded near A
        M = (1 - t)[:, None] * mA[None] + t[:, None] * mB[None]
        P = (1 - t)[:, None, None] * PA[None] + t[:, None, None] * PB[None]
        fe = su.flow.forces(M[[0, -1]], P[[0, -1]]).free_energy
        st = PathString(su.flow, M, P, sc.path, *fe)
        st.climbing = sc.path.climb  # the climbing image from the start (its block moves)
        sp = driver.make_path_stepper(su, sc, st)
        res, saddle = [], []
        for i in range(iters):
            if i == iters // 2:  # a checkpoint and a resume of the stepper
                state = sp.state()
                state = parallel.world().bcast(state if parallel.world().root else None)
                sp = driver.make_path_stepper(su, sc, st)
                sp.restore(state)
            step, _ = driver.advance(st, sp)
            res.append(step.residual)
            saddle.append(step.saddle)
        st.whole()
        if parallel.world().root:
            np.savez(out, M=st.M, P=st.P, residual=np.array(res), saddle=np.array(saddle),
                     size=parallel.world().size)
    finally:
        su.close()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), dict(a.split("=", 1) for a in sys.argv[3:]))
