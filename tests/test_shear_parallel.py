"""The shear problem distributed (issue 5): 2 ranks reproduce the serial run.

The bulk (Stokes, mesh motion, remeshing) is distributed; the membrane state is
replicated on every rank (:class:`pcaps.problem.ShearProblem`).  Under ``mpirun -n 2``
each test runs the problem on ``COMM_WORLD`` and on ``COMM_SELF`` and compares; serially
both are the same run.
"""

import pytest
from petsc4py import PETSc

from pcaps.problem import ShearProblem, ShearSetup
from pcaps.timestepper import MembraneTS

KEYS = ("D", "theta", "omega_tt", "area", "perimeter", "energy_elastic",
        "energy_bending", "max_abs_J_minus_1")


def _run(comm, motion="lagrangian", steps=20, ts=False, bending=0.0):
    pb = ShearProblem(ShearSetup(capillary=0.05, box=8.0, interface_cells=32,
                                 interface_motion=motion, bending_modulus=bending),
                      comm=comm)
    if ts:
        MembraneTS(pb, 0.109 if bending else 0.05).solve(steps * (0.109 if bending
                                                                  else 0.05))
    else:
        for _ in range(steps):
            pb.step(0.05)
    ob = pb.observables()
    # the bulk mesh too: its extension must not depend on the partition
    quality = pb.motion.last_quality["min_scaled_jacobian"]
    return {k: ob[k] for k in KEYS} | {"remeshes": pb.remeshes, "quality": quality}


@pytest.mark.mpi
@pytest.mark.parametrize("motion,steps,rtol", [("lagrangian", 40, 1e-8), ("ale", 20, 1e-6)])
def test_linearly_implicit_steps_on_two_ranks(motion, steps, rtol):
    """At k t = 2 (Lagrangian: two remeshings on the way) / 1 (ALE): the same state."""
    world = _run(PETSc.COMM_WORLD, motion, steps)
    serial = _run(PETSc.COMM_SELF, motion, steps)
    assert world["remeshes"] == serial["remeshes"]
    if motion == "lagrangian":
        assert world["remeshes"] >= 2
    assert world["quality"] == pytest.approx(serial["quality"], rel=rtol)
    for key in KEYS:
        # measured on 2 ranks: 1e-10 (Lagrangian); ALE 3e-8 (the ALE anchor node is the
        # first owned edge of rank 0, so the equal-arc-length nodes differ by O(h^4))
        assert world[key] == pytest.approx(serial[key], rel=rtol, abs=1e-12), key


@pytest.mark.mpi
def test_petsc_ts_with_bending_on_two_ranks():
    """PETSc TS, Newton-Krylov with the paper's Eb (0.208), 4 steps of k dt = 0.109."""
    world = _run(PETSc.COMM_WORLD, steps=4, ts=True, bending=0.208)
    serial = _run(PETSc.COMM_SELF, steps=4, ts=True, bending=0.208)
    for key in KEYS:
        assert world[key] == pytest.approx(serial[key], rel=1e-7, abs=1e-12), key
    assert world["energy_bending"] > 0.1
