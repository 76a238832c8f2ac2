"""Capsule in shear flow, first slice of issue 5 (serial, COMM_SELF).

Measured (W = 8 a0, 48 curve elements, dt = 0.05 / k, linearly implicit Euler):
* a stress-free circle at rest does not move (velocity ~1e-9); a pre-tensioned one
  only shows the h^3 spurious current;
* the enclosed area drifts by < 1e-6 relative over 10 steps (3e-8 at k t = 0.5);
* Ca = 0.05: D(k t = 0.5) = 0.2411 against 0.2308 from the boundary-integral reference
  (unbounded shear), theta 0.6787 against 0.6648 rad; the difference is the first-order
  time step plus the confinement of the W = 8 box;
* the mesh-quality monitor stops the run with MeshQualityError at k t ~ 0.8 (D ~ 0.33),
  before any cell folds: the harmonic extension compresses the first outer layer at the
  capsule tips.  Reaching the steady state needs remeshing or a better extension.
"""

import numpy as np
import pytest

from pcaps.physics.meshmotion import MeshQualityError
from pcaps.problem import ShearProblem, ShearSetup
from pcaps.reference.bim import simulate_shear
from pcaps.solvers import integrate

DT = 0.05


def test_stress_free_circle_at_rest_stays_put():
    pb = ShearProblem(ShearSetup(shear_rate=0.0, interface_cells=32))
    x0 = pb.interface_nodes().copy()
    recs = integrate(pb, DT, 5 * DT)
    assert max(r["max_velocity"] for r in recs[1:]) < 1e-6
    assert np.abs(pb.interface_nodes() - x0).max() < 1e-7
    assert recs[-1]["D"] < 1e-7


def test_pretensioned_circle_at_rest():
    pb = ShearProblem(ShearSetup(shear_rate=0.0, interface_cells=32, reference_radius=0.9))
    x0 = pb.interface_nodes().copy()
    recs = integrate(pb, DT, 5 * DT)
    tau = pb.es * (1 / 0.9 - 1)                 # natural velocity scale tau / mu
    assert max(r["max_velocity"] for r in recs[1:]) < 1e-4 * tau
    assert np.abs(pb.interface_nodes() - x0).max() < 1e-4
    assert abs(recs[-1]["area"] / recs[0]["area"] - 1) < 1e-6


@pytest.fixture(scope="module")
def shear_run():
    pb = ShearProblem(ShearSetup(capillary=0.05, box=8.0, interface_cells=48))
    return pb, integrate(pb, DT, 0.5)


def test_area_conserved_in_shear(shear_run):
    _, recs = shear_run
    drift = max(abs(r["area"] / recs[0]["area"] - 1) for r in recs)
    assert drift < 1e-6


def test_early_deformation_against_bim(shear_run):
    _, recs = shear_run
    ref = simulate_shear(0.05, N=64, t_end=0.5)
    i = int(np.argmin(abs(ref.t - 0.5)))
    d, th = recs[-1]["D"], recs[-1]["theta"]
    assert abs(recs[-1]["t"] - 0.5) < 1e-12
    assert abs(d - ref.D[i]) / ref.D[i] < 0.07          # measured 4.5 %
    assert abs(th - ref.theta[i]) < 0.03                # measured 0.014 rad
    assert recs[-1]["energy_elastic"] > 0


def test_mesh_quality_monitor_stops_before_inversion(shear_run):
    pb, _ = shear_run
    with pytest.raises(MeshQualityError, match="quality threshold"):
        integrate(pb, DT, 1.0)
    assert pb.motion.last_quality["min_scaled_jacobian"] >= pb.setup.min_scaled_jacobian
    assert pb.motion.last_quality["min_signed_area"] > 0
