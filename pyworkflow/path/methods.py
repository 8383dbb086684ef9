"""The path methods (``path.method``, DESIGN.md §6): one runner per method, chosen by
:func:`runner`, so that the command line never branches on the method's name.

* "string": :func:`pyworkflow.path.driver.run_path`, the seed's recipe;
* "gmam": :func:`pyworkflow.path.gmam_run.run_gmam`, the minimum action path from the
  string's path.

Each runner takes (scene, out, resume=, quiet=, max_iter=) and returns the final
:class:`pyworkflow.io.pathfile.PathState`."""

from __future__ import annotations

from pyworkflow.config.choices import Method


def runner(method: str):
    """The run function of ``method`` (a :class:`pyworkflow.config.choices.Method` value)."""
    if Method(method) == Method.GMAM:
        from pyworkflow.path.gmam_run import run_gmam

        return run_gmam
    from pyworkflow.path.driver import run_path

    return run_path


def summary(st, scene, out) -> str:
    """The one line the command line prints for a finished path file."""
    if st.method == Method.GMAM:
        return (f"{scene.name}: action S {st.action:.6g} (Freidlin-Wentzell action of the "
                f"minimum action path; energy, lj units; the rate ~ exp(-S/kT)), the string's "
                f"path {st.mam['action_string']:.6g}, quasi-potential to image {st.mam['crossing']} "
                f"{st.mam['quasi_potential']:.6g}, {st.iteration} rounds, converged {st.converged} "
                f"-> {out}")
    what = ("H_TS - H_III, quasi-energy of the driven system; energy, lj units"
            if scene.shear is not None else "energy, lj units")
    return (f"{scene.name}: barrier {st.barrier:.6g} ({what}), relative residual "
            f"{st.residual:.3e}, {st.iteration} iterations, converged {st.converged}, "
            f"saddle image {st.saddle_index} -> {out}")
