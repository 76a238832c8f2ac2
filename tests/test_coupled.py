"""The coupled capsule: acoustics, streaming, membrane and mesh motion in one problem.

On a coarse mesh of the paper's cavity (2100 cells, 44 interface elements), so that a
few steps take seconds.  What is checked: the acoustic moment by reciprocity equals the
reaction moment of the held membrane; the discrete power balance of a step; both
couplings converge (Newton, per-field residuals); and, under ``mpirun -n 2``, that 2
ranks give the serial numbers.  The runner's outputs, restarts and the stored values of
whole runs are in ``test_coupled_regression.py``.
"""


import numpy as np
import pytest
from capsule_scenes import coarse_scene
from mpi4py import MPI

import pcaps
from pcaps.problem import CapsuleProblem
from pcaps.timestepper import Stepper


@pytest.fixture(scope="module")
def coupled():
    with CapsuleProblem(coarse_scene("time.coupling=partitioned")) as pb:
        yield pb


def test_moment_by_reciprocity_equals_the_held_reaction(coupled):
    """M^a = F^a . u_R (one unit-rotation solve) is the moment of the held problem's reaction."""
    coupled.load.update()
    by_rotation = coupled.load.moment()
    held = coupled.load.traction()
    assert by_rotation < 0                                  # clockwise at 0 < phi < pi/2
    assert by_rotation == pytest.approx(held["moment_N"], rel=1e-8)
    # the tangential jump integrates to the same moment (its projection, to the mesh
    # error: 2.5e-6 measured); on the circle at rest the lever arm is a0
    a0 = coupled.scene["capsule.radius_m"]
    assert held["weights_m"].sum() == pytest.approx(2 * np.pi * a0, rel=1e-6)
    by_traction = a0 * np.sum(held["weights_m"] * held["tangential_Pa"])
    assert by_traction == pytest.approx(by_rotation, rel=2e-5)


def test_load_balance_of_the_unloaded_membrane_is_the_jump(coupled):
    """At rest in its reference shape the membrane carries almost no load: balance = Delta f^a.

    The P3 circle's discrete stretch and curvature are uniform to the interpolation
    error: its elastic + bending load is 5e-5 (normal) and 1e-3 (tangential, a periodic
    pattern of the P3 stretch within each element) of ``max |Delta f^a|`` (coarse mesh),
    6e-5 of the elastic stress scale ``Es / a0``, so
    ``membrane load + Delta f^a`` (:meth:`CapsuleProblem.load_balance`, what
    ``summary.json``'s ``load_balance_rel`` and ``traction_jump.csv`` report) is the jump
    itself, point by point, with the sign of the reaction; at a steady state it vanishes
    (``pcaps verify capsule``, ``docs/results/capsule_phi0_balance.json``).
    """
    assert coupled.steps == 0
    out = coupled.load_balance()
    scale = np.abs(out["normal_Pa"]).max()
    assert scale > 0.01                                     # Pa, the paper's figure 17
    assert np.abs(out["balance_normal_Pa"] - out["normal_Pa"]).max() < 1e-4 * scale
    assert np.abs(out["balance_tangential_Pa"] - out["tangential_Pa"]).max() < 2e-3 * scale
    assert out["balance_rel"] == pytest.approx(1.0, rel=2e-3)
    assert out["moment_N"] == pytest.approx(coupled.load.moment(), rel=1e-8)


def test_fixed_capsule_streaming_gives_the_same_moment():
    """The quasi-static fixed-capsule run of the same scene (another Stokes object) agrees."""
    scene = coarse_scene()
    with CapsuleProblem(scene) as pb:
        pb.load.update()
        m_coupled = pb.load.moment()
    fixed = scene.with_overrides(["scene.physics=acoustics,streaming", "solver.stokes=lu"])
    with CapsuleProblem(fixed) as pb:
        res = pb.solve_streaming()
        m_fixed = res.moment_N
        res.fixed.destroy()
    assert m_coupled == pytest.approx(m_fixed, rel=1e-7)


def _steps(pb, n_steps):
    st = Stepper(pb, pb.scene["time.dt_s"] / pb.scales.time_s)
    records = st.solve(n_steps * pb.scene["time.dt_s"] / pb.scales.time_s / 16)
    st.destroy()
    return records


def test_partitioned_step_power_balance():
    """A converged step: power of the acoustic stress + power of the membrane load = dissipation.

    ``A v = F^a + L`` on the step's operator, so ``v . F^a + v . L = v . A v``; the
    dissipation is integrated from the flow (not ``v . A v``): agreement tests the
    forcing, the load and the solve together.
    """
    with CapsuleProblem(coarse_scene("time.coupling=partitioned")) as coupled:
        _step_power_balance(coupled)


def _step_power_balance(coupled):
    records = _steps(coupled, 2)
    assert all(r["newton_iterations"] <= 5 for r in records)
    fm = coupled.flow_measures
    v = coupled.last_flow
    with coupled.step.curve_at(coupled.positions()):
        load, _, _ = coupled.membrane.load(coupled.state)
    # the membrane's power on the accepted (Lagrangian) nodes
    lay = coupled.stokes.layout
    vec = coupled.stokes.forcing(curve_load=load)
    p_membrane = float(vec.dot(v))
    vec.destroy()
    assert fm["power_acoustic"] > 0
    assert fm["power_acoustic"] + p_membrane == pytest.approx(fm["dissipation"], rel=2e-3)
    assert lay is not None


def test_implicit_coupling_converges_with_named_residuals():
    with CapsuleProblem(coarse_scene("time.coupling=implicit")) as pb:
        records = _steps(pb, 2)
        assert pb.implicit
        for r in records:
            assert r["newton_iterations"] <= 8
            assert set(r["residuals"]) == {"stokes", "acoustics"}
            assert r["residuals"]["acoustics"] < 1e-11      # measured <= 1.5e-12
            assert r["residuals"]["stokes"] < 1e-11         # measured <= 7.4e-13
        ob = pb.observables()
        # regression values of two dt/16 start-up steps (scaled units; 2 ranks: 1e-10)
        assert ob["D"] == pytest.approx(0.000661690874517799, rel=1e-8)
        assert ob["moment_acoustic"] == pytest.approx(-2.0934955545591924e-13, rel=1e-8)
        assert ob["omega_tt"] == pytest.approx(-0.0008925841238057539, rel=1e-8)


def test_confined_mesh_motion_condenses_the_fixed_operators():
    """``mesh_motion.disc_radius_m``: the cells outside never move, their blocks are condensed.

    The acoustic field and the Stokes steps are those of one LU of the whole operator
    (:class:`pcaps.solvers.CondensedLU` is exact): the residuals against the full
    matrices are at round-off, and a fresh LU of the moved mesh's acoustic operator gives
    the same field.
    """
    from pcaps import solvers

    scene = coarse_scene("mesh_motion.disc_radius_m=9.3e-6")
    with CapsuleProblem(scene) as pb:
        records = _steps(pb, 2)
        moving = pb.motion.moving_cells
        comm = MPI.COMM_WORLD
        share = comm.allreduce(int(moving.sum())) / comm.allreduce(len(moving))
        assert 0 < share < 0.5
        moved = np.abs(pb.mesh.cell_coords - pb.motion.reference_cells).max(axis=(1, 2))
        assert comm.allreduce(float(moved[~moving].max(initial=0.0)), op=MPI.MAX) == 0.0
        assert comm.allreduce(float(moved[moving].max(initial=0.0)), op=MPI.MAX) > 1e-4
        ac = pb.acoustics
        assert isinstance(ac.lu, solvers.CondensedLU) and ac.lu.condensations == 1
        assert ac.lu.sizes["changing"] < ac.lu.sizes["fixed"]
        for r in records:
            assert r["residuals"]["stokes"] < 1e-10
            assert r["residuals"]["acoustics"] < 1e-9
        ac.update_geometry()
        field = ac.solve(reuse_factorization=True).copy()
        b = ac.rhs()
        x = b.duplicate()
        ksp = solvers.direct_solver(ac.matrix, "test_whole_acoustics_", ac.comm)
        solvers.solve(ksp, b, x)
        whole = ac.layout.global_to_local(x)
        assert np.abs(field - whole).max() <= 1e-9 * np.abs(whole).max()
        solvers.destroy(ksp, b, x)


@pytest.mark.slow
def test_large_steps_keep_the_tank_treading_rate():
    """5 ms steps: implicit and extrapolated agree, and omega_tt relaxes as at small steps.

    Slow (70 s, two coupled runs): ``pcaps verify capsule`` runs the same cases
    (:func:`pcaps.verify.capsule.large_step_cases`).
    """
    from pcaps.verify.capsule import large_step_cases

    cases = large_step_cases(MPI.COMM_SELF)
    assert all(c["passed"] for c in cases), cases


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                    reason="serial: tmp_path differs between ranks (the suite's time)")
def test_a_run_whose_last_step_remeshed_ends_with_its_plots(tmp_path, monkeypatch):
    """The end of a run draws the streamlines of the final shape even after a remesh.

    A remesh frees the step's flow with the old mesh; the end of the run then solved
    nothing and read the freed flow (a sweep case at alpha0 = 0.85 failed so, after
    954 s).  Here the mesh is rebuilt between the last step and the end of the run, the
    state a run is in when its last accepted step remeshed.
    """
    from pcaps.components import streaming

    end = streaming.final_load

    def end_after_a_remesh(pb, ctx, final):
        pb.remesh()
        assert pb.last_flow is None
        return end(pb, ctx, final)

    monkeypatch.setattr(streaming, "final_load", end_after_a_remesh)
    scene = coarse_scene("output.plots=true", "output.fields=false", "time.end_s=1e-3")
    summary = pcaps.run(scene, tmp_path / "run")
    assert 0 < summary["capsule"]["flow_speed_max_m_s"] < 1e-3
    if MPI.COMM_WORLD.rank == 0:
        assert (tmp_path / "run" / "plots" / "streaming_speed.png").stat().st_size > 0


@pytest.mark.mpi
def test_two_ranks_give_the_serial_numbers():
    """The coupled steps on 2 ranks reproduce a serial run (on a sub-communicator of one)."""
    world = MPI.COMM_WORLD
    scene = coarse_scene("time.coupling=partitioned")

    def run(comm):
        with CapsuleProblem(scene, comm) as pb:
            _steps(pb, 2)
            ob = pb.observables()
            return pb.positions(), ob

    x_par, ob_par = run(world)
    serial = world.Split(color=world.rank, key=0)
    x_ser, ob_ser = run(serial) if world.rank == 0 else (None, None)
    serial.Free()
    x_ser, ob_ser = world.bcast((x_ser, ob_ser), root=0)
    scale = np.abs(x_ser - x_ser.mean(axis=0)).max()
    assert np.abs(x_par - x_ser).max() <= 1e-8 * scale
    for key in ("D", "moment_acoustic", "power_acoustic", "dissipation", "omega_tt"):
        assert ob_par[key] == pytest.approx(ob_ser[key], rel=1e-6, abs=1e-12), key


def test_pure_rotation_at_half_pi_turns_at_the_papers_rate():
    """At phi = pi/2 (figure 7): no deformation, clockwise rotation at 0.45 rev/s (paper).

    Coarse mesh, f = c/(2L): measured -0.459 rev/s from the first step on (and over
    20 ms), D = 4e-5 at 20 ms.
    """
    scene = coarse_scene("drive.phase_rad=1.5707963267948966", "time.coupling=implicit")
    with CapsuleProblem(scene) as pb:
        _steps(pb, 2)
        ob = pb.observables()
        rev_s = ob["omega_tt"] / pb.scales.time_s / (2 * np.pi)
    print(f"phi = pi/2: omega_tt = {rev_s:.4f} rev/s (paper -0.45), D = {ob['D']:.2e}")
    assert rev_s == pytest.approx(-0.45, rel=0.05)
    assert ob["D"] < 1e-4
