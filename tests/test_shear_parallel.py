"""The membrane problem distributed: 2 ranks reproduce the serial run.

The bulk (Stokes, mesh motion, remeshing) is distributed; the membrane state is
replicated on every rank (:class:`pcaps.physics.membrane_state.MembraneState`).  Under
``mpirun -n 2`` each test runs the problem on ``COMM_WORLD`` and on ``COMM_SELF`` and
compares; serially both are the same run.
"""

import pytest
from petsc4py import PETSc

from pcaps.problem import CapsuleProblem
from pcaps.verify.shear import shear_records, shear_scene

KEYS = ("D", "theta", "omega_tt", "area", "perimeter", "energy_elastic",
        "energy_bending", "max_abs_J_minus_1")


def _run(comm, motion="lagrangian", t_end=1.0, dt=0.05, bending=0.0):
    scene = shear_scene(0.05, 8.0, interface_cells=32, interface_nodes=motion,
                        bending=bending)
    with CapsuleProblem(scene, comm) as pb:
        ob = shear_records(pb, dt, t_end)[-1]
        # the bulk mesh too: its extension must not depend on the partition
        quality = pb.motion.last_quality["min_scaled_jacobian"]
        return {k: ob[k] for k in KEYS} | {"remeshes": pb.remeshes, "quality": quality}


@pytest.mark.mpi
@pytest.mark.parametrize("motion,t_end,rtol", [("lagrangian", 2.0, 1e-8), ("ale", 1.0, 1e-8)])
def test_membrane_on_two_ranks(motion, t_end, rtol):
    """At k t = 2 (Lagrangian: two remeshings on the way) / 1 (ALE): the same state."""
    world = _run(PETSc.COMM_WORLD, motion, t_end)
    serial = _run(PETSc.COMM_SELF, motion, t_end)
    assert world["remeshes"] == serial["remeshes"]
    if motion == "lagrangian":
        assert world["remeshes"] >= 2
    assert world["quality"] == pytest.approx(serial["quality"], rel=rtol)
    for key in KEYS:
        # measured on 2 ranks: 1e-10 (Lagrangian and ALE: the node numbering and the
        # ALE anchor do not depend on the partition)
        assert world[key] == pytest.approx(serial[key], rel=rtol, abs=1e-12), key


@pytest.mark.mpi
def test_bending_on_two_ranks():
    """Newton-Krylov with the paper's Eb (0.208 mu k a0^3), 4 steps of k dt = 0.109."""
    world = _run(PETSc.COMM_WORLD, t_end=4 * 0.109, dt=0.109, bending=0.208)
    serial = _run(PETSc.COMM_SELF, t_end=4 * 0.109, dt=0.109, bending=0.208)
    for key in KEYS:
        assert world[key] == pytest.approx(serial[key], rel=1e-7, abs=1e-12), key
    assert world["energy_bending"] > 0.1
