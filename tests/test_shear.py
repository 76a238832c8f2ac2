"""Capsule in shear flow: the CapsuleProblem of a membrane scene, BDF2, remeshing (serial).

Every test builds the scene of :func:`pcaps.verify.shear.shear_scene` and integrates it
with the production stepper (:func:`pcaps.verify.shear.shear_records`), what ``pcaps run``
runs.  Measured on the 2-core dev VM (Ca = 0.05, 48 curve elements, box W = 16 a0 unless
said, k dt = 0.05, Lagrangian membrane nodes):

* a stress-free circle at rest does not move (velocity ~1e-9); a pre-tensioned one only
  shows the h^3 spurious current;
* D(k t = 1) = 0.3566, theta 0.5719 against 0.3506 / 0.5720 from the boundary-integral
  reference in unbounded shear (confinement of the W = 16 box and dt); k t = 2:
  D 0.3968 vs 0.3878, theta 0.4804 vs 0.4804, after 2 remeshings;
* the enclosed area drifts by 4.2e-5 relative to k t = 2 (the BDF2 error);
* with remeshing off, the quality monitor stops the run with MeshQualityError at
  k t = 1.05 in a W = 8 box, before any cell folds.
"""

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.physics.meshmotion import MeshQualityError
from pcaps.problem import CapsuleProblem
from pcaps.reference.bim import simulate_shear
from pcaps.verify.shear import shear_records, shear_scene

#: serial computations (COMM_SELF): under mpirun each rank would repeat them alone;
#: the parallel path of the membrane runs is tests/test_shear_parallel.py
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial (COMM_SELF) tests")

DT = 0.05


def _problem(ca=0.05, box=8.0, **kw):
    return CapsuleProblem(shear_scene(ca, box, **kw), PETSc.COMM_SELF)


def test_stress_free_circle_at_rest_stays_put():
    with _problem(1.0, shear=False, interface_cells=32) as pb:
        x0 = pb.positions().copy()
        recs = shear_records(pb, DT, 5 * DT, capillary=1.0)
        # measured: velocity 5.0e-8, displacement 6.3e-9, D 8e-14 (units Es, a0, mu)
        assert max(r["max_velocity"] for r in recs[1:]) < 2e-7
        assert np.abs(pb.positions() - x0).max() < 3e-8
        assert recs[-1]["D"] < 1e-12


def test_pretensioned_circle_at_rest():
    with _problem(1.0, shear=False, interface_cells=32, prestretch=1 / 0.9) as pb:
        x0 = pb.positions().copy()
        recs = shear_records(pb, DT, 5 * DT, capillary=1.0)
        tau = 1 / 0.9 - 1                      # natural velocity scale tau / mu (Es = 1)
        # measured: velocity 8.2e-7 tau, displacement 1.9e-8, area change 1.1e-15
        assert max(r["max_velocity"] for r in recs[1:]) < 3e-6 * tau
        assert np.abs(pb.positions() - x0).max() < 1e-7
        assert abs(recs[-1]["area"] / recs[0]["area"] - 1) < 1e-13


@pytest.fixture(scope="module")
def bim():
    return simulate_shear(0.05, N=64, t_end=2.0)


@pytest.fixture(scope="module")
def shear_run():
    pb = _problem(0.05, 16.0, bulk_size=2.0, interface_cells=48)
    yield pb, shear_records(pb, DT, 2.0)
    pb.destroy()


def _at(ref, t):
    return float(np.interp(t, ref.t, ref.D)), float(np.interp(t, ref.t, ref.theta))


def test_area_conserved_in_shear(shear_run):
    _, recs = shear_run
    drift = max(abs(r["area"] / recs[0]["area"] - 1) for r in recs)
    assert drift < 1e-4                                  # measured 4.2e-5 to k t = 2


#: (k t, D, theta) of the module's run, what it computes (stored); against BIM in
#: unbounded shear D is 1.71 % and 2.34 % higher (the confinement of the W = 16 box, which
#: falls as 1/W^2, and dt), theta 1.6e-5 and 8.8e-6 rad off
SHEAR_RUN = ((1.0, 0.35660001344627995, 0.5719388563064922, 0.0171),
             (2.0, 0.3968281690111874, 0.480440139566761, 0.0234))


def test_deformation_against_bim(shear_run, bim):
    _, recs = shear_run
    for t, d_run, th_run, d_excess in SHEAR_RUN:
        rec = next(r for r in recs if abs(r["t"] - t) < 1e-9)
        d_ref, th_ref = _at(bim, t)
        print(f"k t = {t}: D {rec['D']:.4f} vs {d_ref:.4f}, theta {rec['theta']:.4f} vs "
              f"{th_ref:.4f}")
        assert (rec["D"] - d_ref) / d_ref == pytest.approx(d_excess, abs=0.003), (t, rec["D"])
        assert abs(rec["theta"] - th_ref) < 1e-4, (t, rec["theta"], th_ref)
        assert rec["D"] == pytest.approx(d_run, rel=1e-7)
        assert rec["theta"] == pytest.approx(th_run, rel=1e-7)
    assert recs[-1]["energy_elastic"] == pytest.approx(1.1874064841341083, rel=1e-6)


def test_remeshing_carries_the_membrane_over(shear_run):
    pb, _ = shear_run
    assert pb.remeshes >= 1                              # the twisted mesh was renewed
    x0 = pb.positions().copy()
    lab0 = pb.state.nodal["labels"].copy()
    area0 = pb.observables()["area"]
    pb.remesh()
    # the membrane keeps its nodes, in their numbering, and its fields
    # measured: positions 2.1e-14, area 4.6e-15, quality of the new mesh 0.720
    assert np.abs(pb.positions() - x0).max() < 2e-13
    assert np.array_equal(pb.state.nodal["labels"], lab0)
    assert abs(pb.observables()["area"] / area0 - 1) < 5e-14
    assert pb.motion.last_quality["min_scaled_jacobian"] > 0.65


def test_mesh_quality_monitor_stops_before_inversion():
    with _problem(0.05, 8.0, interface_cells=48, remesh=False) as pb:
        with pytest.raises(MeshQualityError, match="quality threshold"):
            shear_records(pb, DT, 3.0)
        k_t = pb.time * 0.05                 # t_slow -> 1/k: k t_slow = Ca
        assert k_t == pytest.approx(1.05, abs=0.01)      # measured: the step to k t = 1.05
        assert pb.motion.last_quality["min_scaled_jacobian"] >= pb.min_scaled_jacobian
        assert pb.motion.last_quality["min_signed_area"] > 0


@pytest.mark.slow
def test_verify_shear_quick():
    from pcaps.verify.shear import run

    cases = run(quick=True)
    assert all(c["passed"] for c in cases), [c for c in cases if not c["passed"]]


def test_very_viscous_capsule_turns_like_a_rigid_cylinder():
    """Lambda = 1000: the capsule hardly deforms and turns at -k/2 (free rigid cylinder)."""
    with _problem(0.05, 16.0, bulk_size=2.0, interface_cells=32,
                  viscosity_ratio=1000.0) as pb:
        recs = shear_records(pb, DT, 1.0)
    assert recs[-1]["D"] < 0.002                         # measured 0.00102 at k t = 1
    assert abs(recs[-1]["omega_tt"] / -0.5 - 1) < 1.5e-3  # measured -0.49980 k (4.1e-4)


def test_inner_viscosity_lowers_the_inclination():
    """Paper, section 4: a higher inner viscosity lowers theta (here at k t = 1)."""
    th = []
    for lam in (1.0, 5.0):
        with _problem(0.05, 16.0, bulk_size=2.0, interface_cells=32,
                      viscosity_ratio=lam) as pb:
            th.append(shear_records(pb, DT, 1.0)[-1]["theta"])
    # measured 0.55165 vs 0.57194 (a drop of 0.0203); k t = 4: 0.239 vs 0.449
    assert th[0] - th[1] == pytest.approx(0.0203, rel=0.05)
    assert th[0] == pytest.approx(0.5719390031987701, rel=1e-7)


def test_stress_free_elliptical_rest_shape():
    """aspect_ratio < 1: the ellipse of equal-area radius a0, J_c = 1, D and theta0."""
    with _problem(0.1, 8.0, interface_cells=32, aspect_ratio=0.8,
                  orientation=np.pi / 4) as pb:
        jc = pb.membrane.stretch(pb.state)
        assert np.abs(jc - 1).max() < 3e-5                  # P3 interpolation of labels
        ob = pb.observables()                               # (measured 1.8e-5)
    a1, a2 = 1 / np.sqrt(0.8), np.sqrt(0.8)
    # measured: D 2.9e-8, theta 9e-16, area 1.4e-7 (the P3 curve of 32 elements)
    assert abs(ob["D"] - (a1 - a2) / (a1 + a2)) < 2e-7
    assert abs(ob["theta"] - np.pi / 4) < 1e-12
    assert abs(ob["area"] / np.pi - 1) < 1e-6


def test_enclosed_area_of_the_nodes_is_that_of_the_mesh():
    """MembraneState.enclosed_area (Green's theorem on the P3 curve) = the inner cells' area."""
    with _problem(0.05, 8.0, aspect_ratio=0.7, orientation=0.4, interface_cells=32) as pb:
        area, centroid = pb.state.enclosed_area(pb.positions())
        ob = pb.observables()
        assert area == pytest.approx(ob["area"], rel=1e-13)
        assert np.allclose(centroid, ob["centroid"], rtol=0, atol=1e-12)


def test_conserve_area_keeps_the_area_and_the_shape():
    """time.conserve_area: the area stays exact, D and theta change by less than the time error.

    Ca = 0.05 to k t = 1 at k dt = 0.1, 32 elements (measured: area drift 1.8e-4 without the
    correction, -4e-15 with); D 0.374799 without, 0.374844 with, 0.375009 at dt/2: the
    dilation moves D towards the converged value (by a fifth of the step's error), theta by
    8e-6 against 2.8e-4 for halving the step.
    """
    runs = {}
    for conserve, dt in ((False, 0.1), (True, 0.1), (False, 0.05)):
        with _problem(0.05, 8.0, interface_cells=32, conserve_area=conserve) as pb:
            recs = shear_records(pb, dt, 1.0)
            runs[conserve, dt] = (recs, pb.area_correction_total)
    plain, _ = runs[False, 0.1]
    kept, total = runs[True, 0.1]
    half, _ = runs[False, 0.05]
    drift = abs(plain[-1]["area"] / plain[0]["area"] - 1)
    print(f"area drift {drift:.3g} without, {kept[-1]['area'] / kept[0]['area'] - 1:.3g} with "
          f"(corrections {total:.3g}); D {plain[-1]['D']:.6f} / {kept[-1]['D']:.6f} / "
          f"{half[-1]['D']:.6f} (dt/2); theta {plain[-1]['theta']:.6f} / "
          f"{kept[-1]['theta']:.6f} / {half[-1]['theta']:.6f}")
    # measured: drift 1.786e-4, kept 4.3e-15, corrections 0.673 of the drift (the drift
    # of the corrected run is smaller: it starts from the corrected shapes); D moves by
    # 0.214 of the step's change, theta by 0.031 of it
    assert drift == pytest.approx(1.786e-4, rel=0.02)     # there is something to correct
    assert max(abs(r["area"] / kept[0]["area"] - 1) for r in kept) < 1e-13
    assert total / drift == pytest.approx(0.673, abs=0.03)  # it put back about the drift
    # D: between the uncorrected run and the one at half the step (closer to the first)
    step_change = half[-1]["D"] - plain[-1]["D"]
    assert (kept[-1]["D"] - plain[-1]["D"]) / step_change == pytest.approx(0.214, abs=0.02)
    assert abs(kept[-1]["theta"] - plain[-1]["theta"]) \
        < 0.05 * abs(half[-1]["theta"] - plain[-1]["theta"])


def test_step_flow_conserves_the_area_of_its_own_geometry():
    """Where the area goes: the flow conserves the area of its own geometry, not the nodes'.

    The flow of a step has oint v.n = 0 on the geometry it was solved on (the inner fluid
    is discretely incompressible), but the nodes move on a curve that differs from it by
    the extrapolation error (``freeze``): there the flux, and the step's area change, are
    not zero (measured 1e-16 against 1e-4 and 2e-5).
    """
    with _problem(0.05, 8.0, interface_cells=32) as pb:
        original, seen = pb.accept, []

        def accept(positions, dt, history):
            solved_on = pb.state.positions()          # the mesh of the step's last solve
            velocity = pb.step.trace(pb.last_flow)
            area = pb.state.enclosed_area(solved_on)[0]
            seen.append((abs(pb.state.area_rate(solved_on, velocity)) * dt / area,
                         abs(pb.state.area_rate(positions, velocity)) * dt / area,
                         abs(pb.state.enclosed_area(positions)[0]
                             / pb.state.enclosed_area(history[0])[0] - 1) if history else 0))
            return original(positions, dt, history)

        pb.accept = accept
        shear_records(pb, 0.1, 0.6)
    # measured: on its geometry at most 8.9e-16, on the nodes at least 1.1e-5, the
    # step's area change at least 5.1e-7
    for on_solve, on_nodes, change in seen[3:]:
        assert on_solve < 1e-14
        assert on_nodes > 3e-6 and change > 1e-7
