"""Time loop of the capsule problem (issue 5, slice 1).

:func:`integrate` advances a :class:`~pcaps.problem.ShearProblem` with the linearly
implicit Euler step of :meth:`~pcaps.problem.ShearProblem.step`: one Stokes solve per
step on the current geometry, with the membrane load ``F(x^n)`` on the right-hand side
and its tangent ``dt K(x^n)`` (:func:`~pcaps.physics.membrane.tension_tangent_tensor`)
added to the velocity block, so that the tension responds implicitly to the displacement
``dt u`` of the step (``x^{n+1} = x^n + dt u^{n+1}``, ``F(x^{n+1}) ~ F(x^n) - dt K u``).
This removes the explicit membrane limit ``dt < ~ mu h / Es`` of the stiff tangential
and tension modes; it is first order in time.  Options (prefix ``membrane_``):
``-membrane_dt`` overrides ``dt``; the Stokes solve is ``-membrane_stokes_*`` and the mesh
extension ``-membrane_meshmotion_*`` (MUMPS LU by default).

Not yet here (issue 5): PETSc TS (BDF2) over the DAE with a Newton SNES, step rejection
and retry, progress bar, checkpoints.
"""

from __future__ import annotations

import time

from petsc4py import PETSc


def integrate(problem, dt: float, t_end: float, callback=None, every: int = 1) -> list[dict]:
    """Advance ``problem`` to ``t_end``; return the observables recorded every ``every`` steps.

    ``callback(problem, record)`` is called after each recorded step.  Each record holds
    the observables of :meth:`ShearProblem.observables`, the step information and the
    wall time of the step (``step_s``).
    """
    opts = PETSc.Options("membrane_")
    dt = opts.getReal("dt", dt)
    records = [dict(problem.observables(), step_s=0.0)]
    nsteps = int(round(t_end / dt))
    for n in range(nsteps):
        t0 = time.perf_counter()
        info = problem.step(dt)
        elapsed = time.perf_counter() - t0
        if (n + 1) % every == 0 or n + 1 == nsteps:
            rec = dict(problem.observables(), step_s=elapsed, **info)
            records.append(rec)
            if callback is not None:
                callback(problem, rec)
    return records
