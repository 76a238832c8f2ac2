"""Bending in the membrane dynamics (issue 5): moment form (2.13)/(2.16), implicit steps.

Serial (COMM_SELF).  Measured on the 2-core dev VM:
* with ``h0`` the initial curvature a circle carries no bending load (1.4e-15 of Eb);
* a circle at rest whose reference curvature is ``h0 (1 + 0.2 cos 2 phi)`` relaxes towards
  it: the radial velocity is outward where ``h0`` is larger, and the total energy
  (bending + elastic) decreases at every step;
* the linearly implicit step, with the bending load explicit, is stable at dt = 2e-4
  and folds the mesh at dt = 2e-3 (an explicit bending limit ~ mu h^3 / Eb); PETSc TS
  with Newton-Krylov (``-snes_mf_operator``, the tension Jacobian's exact inverse as
  preconditioner) is stable at dt = 2e-3 and 2e-2 with the energy still decreasing.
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
    u_e = pb.layout.fields["u"].edge_values(loc)
    vel = np.zeros((len(pb._node_ids), 2))
    vel[pb._edge_nodes.ravel()] = u_e.reshape(-1, 2)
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
