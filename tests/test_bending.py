"""Bending in the membrane dynamics (issue 5): moment form (2.13)/(2.16), implicit steps.

Serial (COMM_SELF).  Measured on the 2-core dev VM:
* with ``h0`` the initial curvature a circle carries no bending load (1.4e-15 of Eb);
* a circle at rest whose reference curvature is ``h0 (1 + 0.2 cos 2 phi)`` relaxes towards
  it: the radial velocity is outward where ``h0`` is larger, and the total energy
  (bending + elastic) decreases at every step;
* the linearly implicit step, with the bending load explicit, is stable at dt = 2e-4
  and folds the mesh at dt = 2e-3 (an explicit bending limit ~ mu h^3 / Eb); PETSc TS
  with Newton-Krylov (``-snes_mf_operator``, the tension Jacobian's exact inverse as
  preconditioner) is stable at dt = 2e-3 and 2e-2 with the energy still decreasing;
* with the paper's Eb in the shear scene, steps of 1e-3 s and 1e-4 s are both stable
  (GMRES restart 300, the element-wise bending stiffness added to the preconditioner).
"""

import numpy as np
import pytest

from pcaps.physics.meshmotion import MeshQualityError
from pcaps.problem import ShearProblem, ShearSetup
from pcaps.timestepper import MembraneTS

EB = 0.05


def _relaxing_capsule():
    pb = ShearProblem(ShearSetup(capillary=1.0, shear_rate=0.0, box=8.0, bulk_size=1.0,
                                 interface_cells=32, bending_modulus=EB))
    x = pb.interface_nodes() - pb.center
    pb.h0 = pb.h0 * (1 + 0.2 * np.cos(2 * np.arctan2(x[:, 1], x[:, 0])))
    return pb


def test_initial_curvature_as_h0_gives_no_bending_load():
    pb = ShearProblem(ShearSetup(interface_cells=32, bending_modulus=EB))
    load = pb.bending.load("u", pb.h0[pb._edge_nodes], EB)
    assert np.abs(load).max() < 1e-12 * EB
    assert pb.observables()["energy_bending"] < 1e-20


def test_bending_pushes_towards_the_reference_curvature():
    pb = _relaxing_capsule()
    loc = pb.solve_flow(0.0)
    vel = pb.node_values(loc)
    x = pb.interface_nodes() - pb.center
    ur = np.sum(vel * x, axis=1) / np.linalg.norm(x, axis=1)
    phi = np.arctan2(x[:, 1], x[:, 0])
    assert ur[np.argmin(abs(phi))] > 0 > ur[np.argmin(abs(phi - np.pi / 2))]


def test_explicit_bending_limit_of_the_linearly_implicit_step():
    pb = _relaxing_capsule()
    for _ in range(3):
        pb.step(2e-4)                                    # below the limit: stable
    with pytest.raises(MeshQualityError):
        pb = _relaxing_capsule()
        for _ in range(6):
            pb.step(2e-3)


@pytest.mark.parametrize("dt", [2e-3, 2e-2])
def test_newton_krylov_steps_past_the_explicit_limit(dt):
    pb = _relaxing_capsule()
    energy = []
    mts = MembraneTS(pb, dt, callback=lambda p, info: energy.append(
        p.observables()["energy_bending"] + p.observables()["energy_elastic"]))
    mts.solve(5 * dt)
    assert pb.time == pytest.approx(5 * dt, abs=1e-12)
    assert np.all(np.diff(energy) < 0)
    assert energy[-1] < energy[0]


def test_paper_bending_modulus_at_one_millisecond_steps():
    """Shear scene (Ca = 0.05) with the paper's Eb: k dt = 0.109 (dt = 1e-3 s) is stable.

    Measured: no retried step, 2-3 Newton and ~150 GMRES iterations per step; D(k t =
    1.09) = 0.3428 against 0.3429 with dt = 1e-4 s (150 s for those 104 steps).
    """
    k, mu, a0 = 108.73504893077205, 0.89e-3, 3.1e-6
    eb = 6e-19 / (mu * k * a0**3)                       # 0.208 in units mu k a0^3
    pb = ShearProblem(ShearSetup(capillary=0.05, box=16.0, bulk_size=2.0,
                                 interface_cells=32, bending_modulus=eb))
    dt = 1e-3 * k
    mts = MembraneTS(pb, dt)
    recs = mts.solve(4 * dt)
    assert mts.ts.getStepRejections() == 0
    assert pb.time == pytest.approx(4 * dt, abs=1e-12)
    assert 0.1 < pb.observables()["D"] < 0.3
    assert max(r["newton_iterations"] for r in recs) <= 4
