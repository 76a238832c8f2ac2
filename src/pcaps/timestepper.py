"""PETSc TS over the membrane dynamics: BDF2 (or implicit Euler), Newton, step retry.

The state is the position of every membrane node, ``X`` (2 per node), ordered by
*material* index (:attr:`pcaps.problem.ShearProblem.material`), so that remeshing, which
renumbers the mesh nodes, leaves the TS history valid.  The Lagrangian membrane obeys the
ODE ``X' = V(X)`` with ``V`` the interface velocity of the Stokes flow loaded by the
membrane force ``L(X)`` of (3.6):

    F(t, X, X') = X' - B A^{-1} (L(X) + lift) = 0,

``A`` the Stokes operator (3.5)-(3.6) without the membrane, ``B`` the trace of the
velocity at the membrane nodes.  Within a step, ``A`` is assembled on the geometry
extrapolated from the two last steps, ``x_p = x^n + w (x^n - x^{n-1})`` (second-order
close to the end of the step, so BDF2 keeps its order), and the membrane force is
evaluated on the curve ``X`` itself: the nonlinear solve is in ``X`` only.  The Newton
Jacobian is exact for this residual, ``J = shift I + B A^{-1} K(X)`` with the membrane
tangent ``K = -dL/dX`` (:func:`pcaps.physics.membrane.tension_tangent_tensor`); it is a
shell matrix, and its inverse, the preconditioner, is exact too: ``J d = r`` is

    (A + K B / shift) w = K r / shift,   d = (r - B w) / shift,

one Stokes solve with the membrane tangent -- the operator of the linearly implicit step
of :class:`~pcaps.problem.ShearProblem`.  With ``-ksp_type preonly`` (default) Newton is
exact; the SNES converges in 2-3 iterations at the default tolerances.

Fixed steps (default, ``TSAdapt`` none): the run starts at ``dt / 16`` (a cheap BDF
start) and the step doubles back to ``dt``.  A failed Newton solve makes TS retry the
step with a quarter of the step (``-membrane_ts_adapt_scale_solve_failed``, 0.25 by
default), after which the step doubles back to ``dt`` too.

Adaptive steps (``adaptive=True``): ``TSAdapt`` basic on the local error estimate of
TSBDF (the difference between the BDF solution and the extrapolation of the previous
steps; of the BDF1 start on the first step), in the weighted RMS norm with
``atol = tolerance`` and ``rtol = 0``: the node positions are in units of ``a0`` and
measured from the box corner, so a relative tolerance would depend on the box size.
The run starts at ``dt``; TS rejects a step whose error estimate is above tolerance and
retries it smaller, a failed Newton solve cuts the step as above, and the step
grows by at most 2 per step (the TSBDF clip, which keeps variable-step BDF2 stable)
up to ``dt_max`` (0.5 in ``1/k``, at least ``dt``); a step at ``dt_min`` (1e-6) is
accepted whatever its error.  Everything stays overridable:
``-membrane_ts_adapt_type``, ``-membrane_ts_adapt_dt_max``, ``-membrane_ts_atol``,
``-membrane_ts_rtol``, ``-membrane_ts_adapt_monitor``, ...

Both kinds of rejected steps are counted by ``ts.getStepRejections()`` (Newton failures
alone by ``ts.getSNESFailures()``; :func:`pcaps.run_shear.run_shear` logs them).  A
retried step extrapolates the geometry of ``A`` again to its new, smaller end.  After
each accepted step the mesh follows the membrane (harmonic extension) and is remeshed
when its quality is too low.  Options prefix ``membrane_`` (``-membrane_ts_type
bdf|beuler``, ``-membrane_ts_bdf_order``, ``-membrane_ts_adapt_*``,
``-membrane_snes_*``).  The TS, its vectors and Jacobian are on ``COMM_SELF``, one
identical copy per rank (the membrane state is replicated, see :mod:`pcaps.problem`);
the Stokes solves inside are collective on the mesh's communicator.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.physics import membrane as mb


class MembraneTS:
    """Integrate a :class:`~pcaps.problem.ShearProblem` with PETSc TS (collective).

    Parameters
    ----------
    problem : pcaps.problem.ShearProblem
        The problem, Lagrangian membrane (``interface_motion = "lagrangian"``).
    dt : float
        Time step (scaled, ``1/k``).
    scheme : {"bdf2", "euler"}
        TSBDF of order 2 or TSBEULER.
    callback : callable, optional
        ``callback(problem, info)`` after each accepted step.
    prefix : str
        Options prefix of the TS (and its SNES, KSP, adapt).
    adaptive : bool
        Error-controlled steps (``TSAdapt`` basic on the BDF error estimate); ``dt``
        is then the initial step.  Default: fixed steps ``dt`` after a ``dt / 16``
        start.
    tolerance : float
        Local error tolerance of adaptive steps, on the node positions in units of
        ``a0`` (TS ``atol``; ``rtol = 0``).
    dt_min, dt_max : float
        Step limits of adaptive steps (scaled, ``1/k``); ``dt_max`` is raised to ``dt``
        if smaller.
    """

    def __init__(self, problem, dt: float, scheme: str = "bdf2", callback=None,
                 prefix: str = "membrane_", adaptive: bool = False,
                 tolerance: float = 1e-4, dt_min: float = 1e-6, dt_max: float = 0.5):
        if problem.setup.interface_motion != "lagrangian":
            raise ValueError("MembraneTS needs interface_motion = 'lagrangian'")
        if scheme not in ("bdf2", "euler"):
            raise ValueError(f"scheme must be 'bdf2' or 'euler', got {scheme!r}")
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        self.pb = pb = problem
        self.dt = float(dt)
        self.adaptive = bool(adaptive)
        self.tolerance = float(tolerance)
        self.callback = callback
        comm = PETSc.COMM_SELF
        self.n = 2 * len(pb.material)
        self._history = None                   # (x^{n-1} per material node, dt)
        self._dt_pred = None                   # the step A was extrapolated for
        self._records: list[dict] = []
        self.rejected = 0
        self.snes_failures = 0
        opts = PETSc.Options(prefix)
        if scheme == "bdf2" and not opts.hasName("ts_bdf_order"):
            opts.setValue("ts_bdf_order", 2)
        # in-code defaults of TSAdapt (petsc4py 3.18 has no TSAdapt object): put in the
        # options database for setFromOptions below, unless given, and taken out again,
        # so that fixed and adaptive instances with the same prefix do not leak into
        # each other
        adapt = {"ts_adapt_type": "basic" if self.adaptive else "none"}
        if self.adaptive:
            adapt.update(ts_adapt_dt_min=float(dt_min),
                         ts_adapt_dt_max=max(float(dt_max), self.dt))
        defaults = [name for name in adapt if not opts.hasName(name)]
        for name in defaults:
            opts.setValue(name, adapt[name])
        if not opts.hasName("snes_linesearch_type"):
            opts.setValue("snes_linesearch_type", "basic")   # exact Newton: full steps
        ts = PETSc.TS().create(comm=comm)
        ts.setOptionsPrefix(prefix)
        ts.setType(PETSc.TS.Type.BDF if scheme == "bdf2" else PETSc.TS.Type.BEULER)
        ts.setProblemType(PETSc.TS.ProblemType.NONLINEAR)
        ts.setEquationType(PETSc.TS.EquationType.ODE_IMPLICIT)
        self._f = PETSc.Vec().createSeq(self.n, comm=comm)
        jac = PETSc.Mat().createPython([self.n, self.n], context=_Jacobian(self), comm=comm)
        jac.setUp()
        ts.setIFunction(self._ifunction, self._f)
        ts.setIJacobian(self._ijacobian, jac, jac)
        ts.setPreStep(self._prestep)
        ts.setPostStep(self._poststep)
        ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
        ts.setMaxSNESFailures(-1)
        ts.setMaxStepRejections(-1)
        ts.setTolerances(rtol=0.0, atol=self.tolerance)    # -membrane_ts_rtol/atol win
        snes = ts.getSNES()
        snes.setType("newtonls")
        snes.setTolerances(rtol=1e-10, atol=1e-12, max_it=12)
        ksp = snes.getKSP()
        if pb.bending is not None:
            # the bending load (2.13)/(2.16) is not in the assembled Jacobian: Newton-Krylov
            # with finite-difference products of the residual (a frozen-operator Stokes
            # solve each), preconditioned by the exact inverse of the tension Jacobian
            if not opts.hasName("snes_mf_operator"):
                opts.setValue("snes_mf_operator", True)
            ksp.setType("gmres")
            ksp.setGMRESRestart(300)
            ksp.setTolerances(rtol=1e-8, max_it=300)
        else:
            ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("python")
        pc.setPythonContext(_ExactInverse(self))
        try:
            ts.setFromOptions()
        finally:
            for name in defaults:
                opts.delValue(name)
        self.ts = ts
        self._ksp_a = None
        self._ksp_j = None
        self._remeshes = pb.remeshes

    # -- state <-> problem ---------------------------------------------------------------
    def _nodes(self, vec: PETSc.Vec) -> np.ndarray:
        """Node positions (current mesh numbering) from a material-ordered vector."""
        return vec.getArray(readonly=True).reshape(-1, 2)[self.pb.material]

    def _to_material(self, nodes: np.ndarray, out: PETSc.Vec) -> None:
        arr = out.getArray()
        arr.reshape(-1, 2)[self.pb.material] = nodes

    @contextmanager
    def _membrane_at(self, nodes: np.ndarray):
        """Temporarily place the membrane (only the curve geometry) at ``nodes``."""
        pb = self.pb
        g = pb.mesh.geometry
        loc = pb.mesh.coordinates_local
        saved = loc[g.edge_local].copy()
        loc[g.edge_local] = nodes[pb._loc_nodes].reshape(g.edge_local.shape)
        try:
            yield
        finally:
            loc[g.edge_local] = saved

    def _membrane_terms(self):
        """Load element vectors and tangent element matrices on the current curve."""
        pb = self.pb
        load, mtens = pb.membrane_force()
        kmat = mb.curve_tensor_stiffness(pb.cu, "u", mtens)
        m = int(np.sqrt(kmat.shape[1]))
        return load, kmat.reshape(-1, m, m), mtens

    def _trace(self, x: PETSc.Vec) -> np.ndarray:
        """Velocity at the membrane nodes of a global Stokes vector (nn, 2)."""
        pb = self.pb
        return pb.node_values(pb.layout.global_to_local(x))

    def _curve_vector(self, element_values: np.ndarray) -> PETSc.Vec:
        pb = self.pb
        return fa.assemble_vector(pb.layout, [(pb.cu.local_dofmap("u"), element_values)])

    def _apply_k(self, kmat: np.ndarray, nodes_vec: np.ndarray) -> PETSc.Vec:
        """``K d`` as a global load vector, ``d`` per membrane node (nn, 2)."""
        d_e = nodes_vec[self.pb._own_nodes].reshape(len(self.pb._own_nodes), -1)
        return self._curve_vector(np.einsum("eab,eb->ea", kmat, d_e))

    # -- TS callbacks --------------------------------------------------------------------
    def _prestep(self, ts) -> None:
        """Assemble and factor the Stokes operator on the extrapolated geometry."""
        self._x_now = self._nodes(ts.getSolution())
        if self.pb.remeshes != self._remeshes:            # new layout: new solvers
            self._ksp_a = self._ksp_j = None
            self._remeshes = self.pb.remeshes
        self._assemble(ts.getTimeStep())
        self._t_step = time.perf_counter()
        self._t_start = float(ts.getTime())
        self._newton0 = ts.getSNES().getIterationNumber()

    def _assemble(self, dt: float) -> None:
        """Stokes operator ``A`` on the geometry extrapolated to the end of a step ``dt``."""
        pb = self.pb
        x_now = self._x_now
        if self._history is None:
            x_pred = x_now
        else:
            prev, dt_prev = self._history
            x_pred = x_now + dt / dt_prev * (x_now - prev[pb.material])   # node order
        self._dt_pred = dt
        pb.motion.move(x_pred[pb._loc_nodes], check=False)
        ci = pb.ci
        self._stokes = [ci.matrix(fa.SYMGRAD, "u", "u", pb.viscosity), ci.matrix(fa.GRAD, "u", "p"),
                        ci.matrix(fa.DIV, "p", "u"), ci.matrix(fa.MASS, "p", "p", 0.0)]
        zero_curve = np.zeros((len(pb.cu.local_dofmap("u")),
                               pb.cu.local_dofmap("u").shape[1] ** 2))
        a = pb._coo.assemble(self._stokes + [zero_curve]).copy()
        lift = pb.layout.create_vec()
        lift.set(0.0)
        fa.apply_dirichlet(pb.layout, a, lift, pb._fixed, pb._bc)
        self._lift = lift
        if self._ksp_a is None:
            self._ksp_a = fa.direct_solver(a, "membrane_ts_stokes_", pb.mesh.comm)
        else:
            self._ksp_a.setOperators(a)
        self._a = a

    def _velocity(self, nodes: np.ndarray) -> np.ndarray:
        """``V(X)``: membrane-node velocity of the Stokes flow loaded at ``nodes``."""
        with self._membrane_at(nodes):
            load, _, _ = self._membrane_terms()
            rhs = self._curve_vector(load)
        rhs.axpy(1.0, self._lift)
        sol = self.pb.layout.create_vec()
        fa.solve(self._ksp_a, rhs, sol)
        self._last_solution = sol
        return self._trace(sol)

    def _ifunction(self, ts, t, x, xdot, f) -> None:
        dt = ts.getTimeStep()
        if dt != self._dt_pred and self._history is not None:
            # a retried step (Newton failure or error test): TS changed the step within
            # TSStep, after the pre-step; extrapolate the geometry to the new end
            self._assemble(dt)
        vel = self._velocity(self._nodes(x))
        f_arr = f.getArray()
        f_arr[:] = xdot.getArray(readonly=True)
        f_arr.reshape(-1, 2)[self.pb.material] -= vel

    def _ijacobian(self, ts, t, x, xdot, shift, jmat, pmat) -> None:
        """Assemble and factor ``A + K(X) B / shift`` for the exact inverse of J."""
        pb = self.pb
        self._shift = float(shift)
        with self._membrane_at(self._nodes(x)):
            _, kmat, mtens = self._membrane_terms()
            if pb.bending is not None:
                # approximate bending stiffness: preconditions the Newton-Krylov step
                kmat = kmat + pb.bending.tangent("u", pb.setup.bending_modulus)
            curve = kmat.reshape(len(kmat), -1) / self._shift
        self._kmat = kmat
        # the problem's COO matrix (A was copied out of it in the pre-step)
        m = pb._coo.assemble(self._stokes + [curve])
        zero = pb.layout.create_vec()
        zero.set(0.0)
        zl = np.zeros(pb.layout.local_size)
        fa.apply_dirichlet(pb.layout, m, zero, pb._fixed, zl)
        if self._ksp_j is None:
            self._ksp_j = fa.direct_solver(m, "membrane_ts_jacobian_", pb.mesh.comm)
        else:
            self._ksp_j.setOperators(m)
        jmat.assemble()          # with -snes_mf_operator: sets the base of the MFFD operator

    def _poststep(self, ts) -> None:
        """Move (or remesh) the mesh to the accepted membrane, record, adapt the start."""
        pb = self.pb
        x_new = self._nodes(ts.getSolution())
        dt = float(ts.getTime()) - self._t_start        # the step taken (after retries)
        prev = np.empty_like(self._x_now)
        prev[pb.material] = self._x_now                  # material order: remesh-proof
        self._history = (prev, dt)
        pb.node_velocity = self._trace(self._last_solution) if hasattr(
            self, "_last_solution") else None
        # the time advances only once the mesh has followed (a MeshQualityError leaves
        # the problem at the start of the step, a consistent state for a checkpoint)
        info = pb._finish_step(0.0, None, pb.node_velocity, x_new,
                               {"labels": pb.labels})
        pb.time = float(ts.getTime())
        pb.steps += 1
        snes = ts.getSNES()
        info.update(newton_iterations=snes.getIterationNumber(),
                    linear_iterations=snes.getLinearSolveIterations(),
                    dt=dt, step_s=time.perf_counter() - self._t_step)
        if not self.adaptive and dt < self.dt * (1 - 1e-9):
            # the start (dt/16, dt/8, ...) or after a retried step: double back to dt,
            # never past the end (the step ratio 2 keeps variable-step BDF2 stable)
            left = ts.getMaxTime() - float(ts.getTime())
            if left > 1e-12 * self.dt:
                ts.setTimeStep(min(2 * dt, self.dt, left))
        self._records.append(info)
        if self.callback is not None:
            self.callback(pb, info)

    # -- driver --------------------------------------------------------------------------
    def solve(self, t_end: float) -> list[dict]:
        """Integrate from the problem's time to ``t_end``; return per-step information."""
        pb = self.pb
        x = PETSc.Vec().createSeq(self.n, comm=PETSc.COMM_SELF)
        self._to_material(pb.interface_nodes(), x)
        self.ts.setTime(pb.time)
        self.ts.setMaxTime(t_end)
        self.ts.setStepNumber(0)
        if self.adaptive:
            # dt, or where the previous solve left off (its last accepted step)
            self.ts.setTimeStep(self.dt if self._history is None else self._history[1])
        else:
            self.ts.setTimeStep(self.dt / 16 if self._history is None else self.dt)
        self.ts.setMaxSteps(10**9)
        self.ts.solve(x)
        self.rejected = self.ts.getStepRejections()
        self.snes_failures = self.ts.getSNESFailures()
        return self._records


class _Jacobian:
    """Shell ``J = shift I + B A^{-1} K(X)`` (used only if a Krylov method is asked for)."""

    def __init__(self, owner: MembraneTS):
        self.owner = owner

    def mult(self, mat, d, out) -> None:
        o = self.owner
        pb = o.pb
        dn = o._nodes(d)
        sol = pb.layout.create_vec()
        fa.solve(o._ksp_a, o._apply_k(o._kmat, dn), sol)
        res = o._shift * dn + o._trace(sol)
        o._to_material(res, out)


class _ExactInverse:
    """Preconditioner applying ``J^{-1}`` exactly through one Stokes+tangent solve."""

    def __init__(self, owner: MembraneTS):
        self.owner = owner

    def apply(self, pc, r, out) -> None:
        o = self.owner
        pb = o.pb
        rn = o._nodes(r)
        rhs = o._apply_k(o._kmat, rn)
        rhs.scale(1.0 / o._shift)
        w = pb.layout.create_vec()
        fa.solve(o._ksp_j, rhs, w)
        o._to_material((rn - o._trace(w)) / o._shift, out)
