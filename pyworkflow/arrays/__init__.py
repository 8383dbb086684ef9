"""The array engine of the fixed-position path (issue 24): every image's forces as
batched segment sums over the static pair list, in JAX (float64, CPU or GPU), the
same numbers as the ``sph/korteweg`` pair style.  ``pairs``: the pair geometry taken
from a LAMMPS session once; ``model``: F_h, its gradients (autodiff) and the pair
friction as JAX functions; ``engine``: :class:`ArrayEngine` (the engine role of
:mod:`pyworkflow.lammps.engine`) and ``make_engine``, the one factory of every engine."""
