"""Fingerprint of fluid-only runs of pair sph/korteweg (not in CI): energy and a SHA-1 of
the forces, positions and velocities after 30 NVE steps, for six settings (friction +
noise + split, plain, friction + stabilize + split; newton on and off).  Run it with the
plugin built before and after a change: equal output means the fluid-only style is
unchanged bit for bit (done for the walls increment: equal to the build of bb39e8d).

    .venv/bin/python analysis/fluid_only_fingerprint.py > before.txt   # old build
    .venv/bin/python analysis/fluid_only_fingerprint.py > after.txt    # new build
    diff before.txt after.txt
"""
import sys, hashlib, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
from pyworkflow.lammps.session import ParticleSystem, PairSettings
from pyworkflow.testing.reference import random_config
out = []
for kw in [dict(eta=(1.0, 2.0), kT=0.01, split=True), dict(), dict(eta=(1.0,1.0), split=True, stabilize=0.5)]:
    for newton in (True, False):
        box, x, m = random_config(2, n_per_side=10, seed=3)
        s = ParticleSystem(box, x, m, PairSettings(sigma=0.6, kappa=1.0, **kw), newton=newton, timestep=0.01)
        s.evaluate()
        e0 = s.energy(); f = s.forces()
        s.lmp.command("fix nve all nve"); s.lmp.command("run 30 post no")
        xs = s.positions_now(); vs = s.velocities_now()
        h = hashlib.sha1(np.ascontiguousarray(np.concatenate([f.ravel(), xs.ravel(), vs.ravel(), [e0, s.energy()]])).tobytes()).hexdigest()
        out.append(f"{kw} newton={newton} E0={e0!r} E={s.energy()!r} {h}")
        s.close()
print("\n".join(out))
