"""Bending in the membrane dynamics (issue 5): moment form (2.13)/(2.16), implicit steps.

Serial (COMM_SELF).  Measured on the 2-core dev VM:
* with ``h0`` the initial curvature a circle carries no bending load (1.4e-15 of Eb);
* a circle at rest whose reference curvature is ``h0 (1 + 0.2 cos 2 phi)`` relaxes towards
  it: the radial velocity is outward where ``h0`` is larger, and the total energy
  (bending + elastic) decreases at every step;
* the stepper's Newton steps (chord iterations on the factored step operator: Stokes +
  dt x the membrane's nodal tangent, exact for the tension, a banded finite-difference
  Jacobian for bending) are stable at dt = 2e-3 and 2e-2 with the energy still
  decreasing, far past the explicit bending limit ~ mu h^3 / Eb (a step with the bending
  load explicit folds the mesh at dt = 2e-3);
* with the paper's Eb in the shear scene, steps of 1e-3 s and 1e-4 s are both stable.
"""

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.problem import CapsuleProblem
from pcaps.verify.shear import shear_records, shear_scene

#: serial computations (COMM_SELF): under mpirun each rank would repeat them alone;
#: the parallel path of the membrane runs is tests/test_shear_parallel.py
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial (COMM_SELF) tests")

EB = 0.05


def _relaxing_capsule():
    pb = CapsuleProblem(shear_scene(1.0, 8.0, shear=False, bulk_size=1.0,
                                    interface_cells=32, bending=EB), PETSc.COMM_SELF)
    x = pb.positions() - pb.center
    h0 = pb.state.nodal["h0"]
    pb.state.nodal["h0"] = h0 * (1 + 0.2 * np.cos(2 * np.arctan2(x[:, 1], x[:, 0])))
    return pb


def test_initial_curvature_as_h0_gives_no_bending_load():
    with CapsuleProblem(shear_scene(0.05, 8.0, interface_cells=32, bending=EB),
                        PETSc.COMM_SELF) as pb:
        st = pb.state
        load = pb.membrane.bending.load("v", st.nodal["h0"][st.own_nodes], pb.membrane.eb)
        assert np.abs(load).max() < 3e-14 * pb.membrane.eb      # measured 4.3e-15
        assert pb.observables()["energy_bending"] < 1e-30       # measured 7e-36


def test_bending_pushes_towards_the_reference_curvature():
    with _relaxing_capsule() as pb:
        loc = pb.solve_flow()
        vel = pb.state.node_values(pb.stokes.layout.fields["v"], loc)
        x = pb.positions() - pb.center
    ur = np.sum(vel * x, axis=1) / np.linalg.norm(x, axis=1)
    phi = np.arctan2(x[:, 1], x[:, 0])
    out, inward = ur[np.argmin(abs(phi))], ur[np.argmin(abs(phi - np.pi / 2))]
    assert out > 0 > inward
    # measured +4.49093e-3 and -4.49076e-3 (mu = Es = a0 = 1): the cos 2 phi mode, the
    # two ends equal to 4e-5
    assert out == pytest.approx(4.490933e-3, rel=1e-5)
    assert inward == pytest.approx(-out, rel=2e-4)


@pytest.mark.parametrize("dt, released", [(2e-3, 1.351989e-3), (2e-2, 1.329690e-2)])
def test_newton_krylov_steps_past_the_explicit_limit(dt, released):
    """``released``: the share of the energy given up to ``5 dt`` (measured, stored)."""
    with _relaxing_capsule() as pb:
        recs = shear_records(pb, dt, 5 * dt, capillary=1.0)
        assert pb.time == pytest.approx(5 * dt, abs=1e-12)
    energy = [r["energy_bending"] + r["energy_elastic"] for r in recs]
    assert np.all(np.diff(energy) < 0)
    assert 1 - energy[-1] / energy[0] == pytest.approx(released, rel=1e-5)


def test_paper_bending_modulus_at_one_millisecond_steps():
    """Shear scene (Ca = 0.05) with the paper's Eb: k dt = 0.109 (dt = 1e-3 s) is stable.

    Measured: no retried step, 2-4 Newton iterations per step (one factored solve each);
    D(k t = 1.09) = 0.3428 against 0.3429 with dt = 1e-4 s; here (4 steps, k t = 0.435)
    D = 0.195454, theta 0.681244, against 0.196074 and 0.681648 with dt = 1e-4 s.
    """
    k, mu, a0 = 108.73504893077205, 0.89e-3, 3.1e-6
    eb = 6e-19 / (mu * k * a0**3)                       # 0.208 in units mu k a0^3
    dt = 1e-3 * k
    with CapsuleProblem(shear_scene(0.05, 16.0, bulk_size=2.0, interface_cells=32,
                                    bending=eb), PETSc.COMM_SELF) as pb:
        recs = shear_records(pb, dt, 4 * dt)
        assert pb.time * 0.05 == pytest.approx(4 * dt, abs=1e-12)
        ob = pb.observables()
    assert ob["D"] == pytest.approx(0.19545386897956255, rel=1e-6)
    assert ob["theta"] == pytest.approx(0.6812441480768996, rel=1e-6)
    assert ob["D"] == pytest.approx(0.196074, rel=0.006)          # dt/10: the time error
    assert not any(r.get("rejections") for r in recs[1:])
    assert max(r["newton_iterations"] for r in recs[1:]) <= 4
