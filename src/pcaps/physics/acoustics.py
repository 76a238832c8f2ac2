"""First-order viscous acoustics: the complex displacement and pressure amplitudes.

The fast-time-scale problem of section 2.1 of the paper, eqs (2.6)-(2.9), in the weak
form (3.1) with the wall conditions (3.2)-(3.3), time dependence ``e^{+i omega t}``.

Formulation (docs/design.md section 1, points 0 and 0b)
-------------------------------------------------------
Equation (2.9) as printed has a sign slip; from (2.6)-(2.7) with
``p1 = -rho0 c0^2 div(xi)`` the first-order stress is

``P1 = -beta p1 I + i omega mu (grad xi + grad xi^T)``,
``beta = 1 + i omega (mu_b - 2/3 mu) / (rho0 c0^2)``.

A displacement-only P3 solve gives a pressure ``-rho0 c0^2 div(xi)`` dominated by noise,
so the pressure is its own continuous P2 field (a mixed, Taylor-Hood-like form):

``int_B [-rho0 omega^2 xi . eta + i omega mu 2 eps(xi) : eps(eta) - beta p1 div(eta)] = 0``
(momentum (2.8) tested with ``eta``: the weak form (3.1)),

``int_B [div(xi) + p1 / (rho0 c0^2)] q = 0``  (the constitutive relation of (2.6)).

Grad-div (augmented-Lagrangian) stabilization.  In the bulk the viscous term is ~1e-5
of the bulk term at the mesh scale, and the plain mixed form above is then a mixed
Helmholtz problem whose continuous-Lagrange pair controls ``xi`` only through
``grad p_h``: measured on the 1-D exact solution, ``p1`` converges at rate 3 but ``xi``
only at rate 2.  The momentum equation therefore carries the consistent term
``gamma int_B [div(xi) + p1 / (rho0 c0^2)] div(eta)`` with ``gamma = rho0 c0^2`` of the
phase (the exact solution makes the bracket vanish pointwise, so nothing changes in
the continuous problem); it restores rate 4 for ``xi`` (error 4e3 times smaller on the
finest 1-D mesh) and keeps rate 3 for ``p1``.  With this choice the real part of the
momentum equation is the displacement form ``-rho0 omega^2 xi - rho0 c0^2 grad div xi``
and ``p1`` enters it only through the bulk-viscous factor.

``rho0, c0, mu, mu_b`` are piecewise constant: the inner and outer fluids of Table 1.
The membrane is acoustically transparent (section 2.1), so ``xi``, ``p1`` and the
traction are continuous across it: both fields are continuous on the whole cavity B.
A ``rigid`` capsule is an immovable no-slip body: the inner region is removed by giving
its cells zero coefficients and constraining every DOF of an inner cell to zero, except
the pressure DOFs on the interface, which belong to the outer fluid.

Scaled units (docs/design.md 1.5)
---------------------------------
Lengths in units of ``length_scale_m`` (the mesh's own unit, e.g. ``a0``), time in
units of ``1/omega``, the displacement in units of the drive amplitude ``u0`` and the
pressure in units of ``p_ref = rho_out c_out^2 u0 / length_scale``.  The dimensionless
coefficients are then (``l`` the length scale, subscript ``ref`` the outer fluid)

* mass ``m = (rho0 / rho_ref) (omega l / c_ref)^2``,
* viscosity ``nu = omega mu / (rho_ref c_ref^2)``,
* bulk-viscous factor ``b = omega (mu_b - 2/3 mu) / (rho0 c0^2)`` (``beta = 1 + i b``),
* compliance ``s = rho_ref c_ref^2 / (rho0 c0^2)``,

and the discrete problem is
``[-m M + i nu K + (g/s) V] xi + (beta - g) G p = 0``, ``D xi - s Mp p = 0``
with the mass ``M``, the symmetric-gradient form ``K = 2 eps:eps``, the grad-div form
``V = div(xi) div(eta)``, ``G = -p div eta``, ``D = -q div xi``, the pressure mass ``Mp``
and ``g`` the grad-div factor (1 by default: ``gamma = rho0 c0^2``).

Real form
---------
PETSc is real: the four fields ``xi_re, xi_im`` (vector P3) and ``p_re, p_im`` (scalar
P2), twelve blocks named by their (test, trial) fields
(:mod:`pcaps.physics.acoustics_operator`).

Walls (3.2)-(3.3) and corners
-----------------------------
On the left and right walls ``xi = u0 e_x``, on the bottom and top walls
``xi = u0 e^{i phi} e_y``: each wall moves along its normal, and the tangential
component is no-slip (zero).  At the four corners, which belong to two walls, each
wall keeps its own normal component: ``xi = u0 (1, e^{i phi})``, the value of the
superposed plane standing waves and the only choice that is the limit of both walls'
normal motions.  The tangential no-slip of each wall is then violated within one wall
cell at each corner, an area of order ``h_wall^2`` (``~1e-16 m^2``).

Solver
------
MUMPS LU (options prefix ``acoustics_``).  :class:`AcousticProblem` keeps the unit
element matrices and its :class:`~pcaps.physics.acoustics_operator.AcousticOperator`,
the constrained operator (assembled in place, rows and columns of the wall DOFs
replaced by the identity) and the lift, the small rectangular block
``A[:, wall DOFs]`` of the unconstrained operator, so that a new phase only needs a new
right-hand side, a new frequency or geometry only a refill
(``MatSetValuesCOO``) and a numerical refactorization with the symbolic analysis kept,
and, with ``reuse_factorization=True``, a lagged factorization serves as the
preconditioner of GMRES on slowly changing geometry (the coupled time stepper's case).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.element import LagrangeTriangle
from pcaps.fem.points import PointLocator
from pcaps.fem.space import FieldSpec, Layout
from pcaps.materials import Fluid
from pcaps.mesh import labels
from pcaps.physics.acoustics_operator import AcousticOperator, real_form, unit_matrices

#: the fields of the acoustic layout, in section order
FIELDS = ("xi_re", "xi_im", "p_re", "p_im")


@dataclass
class QuadratureFields:
    """First-order fields at the quadrature points of a cell integrator (SI units).

    Attributes
    ----------
    points_m : ndarray (nc, nq, 2)
        Physical positions (m).
    xi : ndarray (nc, nq, 2), complex
        Displacement amplitude (m).
    grad_xi : ndarray (nc, nq, 2, 2), complex
        ``grad_xi[..., a, b] = d xi_a / d x_b`` (dimensionless).
    p1 : ndarray (nc, nq), complex
        Pressure amplitude (Pa), the mixed P2 field; use ``-p1 / (rho0 c0^2)`` wherever
        ``div(xi)`` is needed (docs/design.md 0b).
    v1 : ndarray (nc, nq, 2), complex
        Velocity amplitude ``i omega xi`` (m/s).
    """

    points_m: np.ndarray
    xi: np.ndarray
    grad_xi: np.ndarray
    p1: np.ndarray
    v1: np.ndarray


class AcousticProblem:
    """The first-order viscous acoustic problem (3.1)-(3.3) on a mesh (collective).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        Mesh of the cavity B in units of ``length_scale_m``; regions ``INNER`` (capsule),
        ``OUTER`` and ``WALL_STRIP`` (outer fluid); walls tagged ``WALL_*``.
    length_scale_m : float
        The mesh's length unit in metres.
    outer : Fluid
        The fluid outside the capsule (also the reference of the scaling).
    inner : Fluid or None
        The fluid inside the capsule (``None``: the outer fluid everywhere).
    omega : float
        Angular frequency (rad/s).
    amplitude_m : float
        Wall displacement amplitude u0 (m).
    phase_rad : float
        Phase phi of the top/bottom drive relative to the left/right drive (3.3).
    rigid : bool
        The capsule is a rigid, immovable no-slip body (the ``INNER`` region removed).
    degree : int
        Degree of ``xi`` (3 default); the pressure has ``degree - 1``.
    walls : {"cavity", "slip_y"}
        ``"cavity"``: (3.2)-(3.3).  ``"slip_y"``: ``xi = u0 e_x`` on the left and right
        walls, symmetry (``xi_y = 0``, no tangential traction) on the bottom and top
        (the 1-D verification problem).
    prefix : str
        Options prefix of the solver (``acoustics_``).
    grad_div : float
        Factor ``g`` of the consistent grad-div term (``gamma = g rho0 c0^2``); 0 gives
        the plain mixed form.
    moving_cells : ndarray of bool or None
        The local cells whose geometry may change (a mesh motion confined to a disc,
        :class:`pcaps.physics.meshmotion.MeshMotion`): the operator on the others is
        condensed once and a new geometry refactors only the moving part
        (:class:`pcaps.solvers.CondensedLU`).  ``None``: one LU of the whole, lagged
        as a preconditioner while the mesh moves (:class:`pcaps.solvers.LaggedLU`).
    """

    def __init__(self, mesh, length_scale_m: float, outer: Fluid, inner: Fluid | None,
                 omega: float, amplitude_m: float = 1e-11, phase_rad: float = 0.0,
                 rigid: bool = False, degree: int = 3, walls: str = "cavity",
                 prefix: str = "acoustics_", grad_div: float = 1.0,
                 moving_cells: np.ndarray | None = None):
        if walls not in ("cavity", "slip_y"):
            raise ValueError(f"AcousticProblem: walls must be 'cavity' or 'slip_y', got {walls!r}")
        if degree not in (2, 3):
            raise ValueError("AcousticProblem: degree must be 2 or 3")
        self.mesh = mesh
        self.comm = mesh.comm
        self.length_scale = float(length_scale_m)
        self.outer = outer
        self.inner = inner if inner is not None else outer
        self.omega = float(omega)
        self.amplitude = float(amplitude_m)
        self.phase = float(phase_rad)
        self.rigid = bool(rigid)
        self.degree = degree
        self.walls = walls
        self.prefix = prefix
        self.grad_div = float(grad_div)
        self.moving_cells = None if moving_cells is None else np.asarray(moving_cells, bool)
        self.layout = Layout(mesh, [FieldSpec("xi_re", degree, 2), FieldSpec("xi_im", degree, 2),
                                    FieldSpec("p_re", degree - 1, 1),
                                    FieldSpec("p_im", degree - 1, 1)])
        self.integrator = fa.CellIntegrator(self.layout, 2 * degree + 2)
        self.inner_cells = mesh.cell_region == labels.INNER
        self.active = (~self.inner_cells if self.rigid else np.ones(mesh.num_cells, bool))
        self.lu: solvers.Factorization | None = None
        self.relative_residual = float("nan")
        self._setup_constraints()
        #: the real form by named blocks: the constrained matrix (refilled in place,
        #: factorized) and the lift of the constraints
        self.op = AcousticOperator(self.layout, prefix, self._bc_local)
        self.matrix: PETSc.Mat = self.op.matrix
        self.timings = {"assembly_s": 0.0, "factorization_s": 0.0, "solve_s": 0.0}
        self.ksp_iterations = 0
        self.solution: PETSc.Vec | None = None
        self.solution_local: np.ndarray | None = None
        self.update_geometry()

    # -- scales and coefficients ------------------------------------------------------
    @property
    def pressure_scale(self) -> float:
        """Pressure unit ``rho_out c_out^2 u0 / l`` (Pa)."""
        return self.outer.bulk_modulus * self.amplitude / self.length_scale

    @property
    def scales(self) -> dict[str, float]:
        """Units of the scaled problem: length (m), time (s), displacement (m), pressure (Pa)."""
        return {"length_m": self.length_scale, "time_s": 1.0 / self.omega,
                "displacement_m": self.amplitude, "pressure_Pa": self.pressure_scale}

    def _cell_property(self, attr: str) -> np.ndarray:
        return np.where(self.inner_cells, getattr(self.inner, attr), getattr(self.outer, attr))

    def coefficients(self) -> dict[str, np.ndarray]:
        """Dimensionless per-cell coefficients ``m, nu, b, s`` (see the module docstring)."""
        rho = self._cell_property("density")
        c = self._cell_property("sound_speed")
        mu = self._cell_property("viscosity")
        mub = self._cell_property("bulk_viscosity")
        ref = self.outer
        w = self.omega
        on = self.active.astype(float)
        return {
            "m": on * rho / ref.density * (w * self.length_scale / ref.sound_speed) ** 2,
            "nu": on * w * mu / ref.bulk_modulus,
            "b": on * w * (mub - 2.0 / 3.0 * mu) / (rho * c**2),
            "s": on * ref.bulk_modulus / (rho * c**2),
        }

    # -- assembly ---------------------------------------------------------------------
    def update_geometry(self) -> None:
        """Recompute the unit element matrices from ``mesh.cell_coords`` and refill (collective).

        Call after the mesh moved; the next :meth:`solve` refactorizes (or, with
        ``reuse_factorization``, uses the lagged factorization as a preconditioner).
        """
        t0 = time.perf_counter()
        self._unit = unit_matrices(self.integrator)
        self.timings["assembly_s"] += time.perf_counter() - t0
        self._refill()

    def set_frequency(self, omega: float) -> None:
        """Change the angular frequency; refills the matrix (collective)."""
        self.omega = float(omega)
        self._refill(everything=True)

    def set_phase(self, phase_rad: float) -> None:
        """Change the drive phase phi of (3.3); only the right-hand side changes."""
        self.phase = float(phase_rad)

    def _refill(self, everything: bool = False) -> None:
        t0 = time.perf_counter()
        self.op.refill(real_form(self._unit, self.coefficients(),
                                 self.active.astype(float)[:, None], self.grad_div))
        if self.lu is not None:
            self.lu.changed(everything=everything)
        self.timings["assembly_s"] += time.perf_counter() - t0

    # -- boundary conditions ----------------------------------------------------------
    def _component_dofs(self, name: str, comp: int) -> np.ndarray:
        fld = self.layout.fields[name]
        nc = fld.cell_local.shape[0]
        return np.unique(fld.cell_local.reshape(nc, -1, fld.ncomp)[:, :, comp])

    def _setup_constraints(self) -> None:
        lay = self.layout
        mesh = self.mesh
        mcomm = self.comm.tompi4py()
        xy = mesh.vertex_xy
        lo = np.array([mcomm.allreduce(float(xy[:, d].min()) if len(xy) else np.inf,
                                       op=MPI.MIN) for d in range(2)])
        hi = np.array([mcomm.allreduce(float(xy[:, d].max()) if len(xy) else -np.inf,
                                       op=MPI.MAX) for d in range(2)])
        self.box = (lo, hi)
        lr = (labels.WALL_LEFT, labels.WALL_RIGHT)
        tb = (labels.WALL_BOTTOM, labels.WALL_TOP)
        parts = []
        for name in ("xi_re", "xi_im"):
            if self.walls == "cavity":
                parts.append(lay.boundary_dofs(name, labels.WALLS))
            else:
                parts.append(lay.boundary_dofs(name, lr))
                ydofs = self._component_dofs(name, 1)
                parts.append(np.intersect1d(lay.boundary_dofs(name, tb), ydofs))
        if self.rigid and mcomm.allreduce(bool(self.inner_cells.any()), op=MPI.LOR):
            # the rigid body: its displacement DOFs (interface included) and the pressure
            # DOFs of no outer cell, as every rank sees them (a rank may own an interface
            # DOF through outer cells only)
            inside, mark = self.inner_cells, lay.marked_on_any_rank
            for name in ("xi_re", "xi_im"):
                parts.append(mark(lay.fields[name].cell_local[inside].ravel()))
            for name in ("p_re", "p_im"):
                cl = lay.fields[name].cell_local
                parts.append(np.setdiff1d(mark(cl[inside].ravel()), mark(cl[~inside].ravel())))
        self._bc_local = np.unique(np.concatenate(parts)).astype(np.int32)

    def wall_displacement(self, x: np.ndarray) -> np.ndarray:
        """Scaled complex wall displacement (3.2)-(3.3) at points ``x`` (..., 2).

        ``xi_x = 1`` on the left/right walls, ``xi_y = e^{i phi}`` on the bottom/top
        walls, zero tangential components; at corners both normal components.
        """
        lo, hi = self.box
        tol = 1e-9 * float(np.max(hi - lo))
        on_lr = (np.abs(x[..., 0] - lo[0]) < tol) | (np.abs(x[..., 0] - hi[0]) < tol)
        on_tb = (np.abs(x[..., 1] - lo[1]) < tol) | (np.abs(x[..., 1] - hi[1]) < tol)
        out = np.zeros(x.shape[:-1] + (2,), complex)
        out[..., 0] = on_lr
        if self.walls == "cavity":
            out[..., 1] = on_tb * np.exp(1j * self.phase)
        return out

    def _boundary_vector(self) -> PETSc.Vec:
        ci = self.integrator
        bc = np.zeros(self.layout.local_size)
        ci.interpolate("xi_re", lambda x: self.wall_displacement(x).real, bc)
        ci.interpolate("xi_im", lambda x: self.wall_displacement(x).imag, bc)
        keep = np.zeros(self.layout.local_size)
        keep[self._bc_local] = bc[self._bc_local]
        vec = self.layout.create_vec()
        vec.zeroEntries()
        self.layout.local_to_global_insert(keep, vec)
        return vec

    def rhs(self) -> PETSc.Vec:
        """Right-hand side: the lift ``-A x_bc`` and ``x_bc`` on constrained rows (collective)."""
        xbc = self._boundary_vector()
        b = self.op.lifted(xbc)
        xbc.destroy()
        return b

    # -- solve ------------------------------------------------------------------------
    def _direct_solver(self) -> solvers.Factorization:
        """Return the LU of the operator: condensed when the moving cells are given (collective)."""
        return solvers.layout_lu(self.matrix, self.layout, self.moving_cells, self.prefix,
                                 self.comm)

    @property
    def ksp(self) -> PETSc.KSP | None:
        """The KSP of the direct solver (None before the first solve)."""
        return self.lu.ksp if self.lu is not None else None

    def factorizations(self) -> list[solvers.Factorization]:
        """Return the factorizations this problem keeps (its operator's, once it exists)."""
        return [self.lu] if self.lu is not None else []

    def solve(self, reuse_factorization: bool = False, max_lagged_iterations: int = 30
              ) -> np.ndarray:
        """Solve for the current frequency, phase and geometry (collective).

        Parameters
        ----------
        reuse_factorization : bool
            When the matrix changed since the last factorization, keep the old
            factorization as the preconditioner of GMRES (rtol 1e-12) instead of
            refactorizing; refactorize only when GMRES fails or needs more than
            ``max_lagged_iterations`` iterations (:class:`pcaps.solvers.LaggedLU`).
        max_lagged_iterations : int
            Iteration budget of a lagged solve.

        Returns
        -------
        ndarray
            The local solution array (also kept as :attr:`solution_local`).
        """
        lu = self.lu if self.lu is not None else self._direct_solver()
        self.lu = lu
        lu.max_it = int(max_lagged_iterations)
        b = self.rhs()
        x = self.layout.create_vec() if self.solution is None else self.solution
        before = dict(lu.timings)
        self.ksp_iterations = lu.solve(b, x, reuse=reuse_factorization, detail="acoustics")
        for k in ("factorization_s", "solve_s"):
            self.timings[k] += lu.timings[k] - before[k]
        r = b.duplicate()
        assert self.matrix is not None
        self.matrix.mult(x, r)
        r.axpy(-1.0, b)
        #: || A x - b || / || b || of the last solve
        self.relative_residual = float(r.norm() / b.norm())
        r.destroy()
        return self._finish(x, b)

    def _finish(self, x: PETSc.Vec, b: PETSc.Vec) -> np.ndarray:
        b.destroy()
        self.solution = x
        self.solution_local = self.layout.global_to_local(x)
        return self.solution_local

    # -- derived fields ---------------------------------------------------------------
    def _require_solution(self) -> np.ndarray:
        if self.solution_local is None:
            raise RuntimeError("AcousticProblem: call solve() first")
        return self.solution_local

    def quadrature_fields(self, integrator: fa.CellIntegrator | None = None
                          ) -> QuadratureFields:
        """``xi``, ``grad xi``, ``p1`` and ``v1`` at quadrature points, SI units (local).

        ``integrator`` must be a :class:`~pcaps.fem.assemble.CellIntegrator` of this
        problem's :attr:`layout` (any rule); default the problem's own.  This is what the
        streaming forcing needs (quadratic in the first-order fields).
        """
        loc = self._require_solution()
        ci = integrator or self.integrator
        xr, gr = ci.evaluate("xi_re", loc, gradient=True)
        xi_, gi = ci.evaluate("xi_im", loc, gradient=True)
        pr = ci.evaluate("p_re", loc)[..., 0]
        pi_ = ci.evaluate("p_im", loc)[..., 0]
        xq, _, _ = ci.geometry()
        u0, ell = self.amplitude, self.length_scale
        xi = u0 * (xr + 1j * xi_)
        return QuadratureFields(points_m=xq * ell, xi=xi,
                                grad_xi=(u0 / ell) * (gr + 1j * gi),
                                p1=self.pressure_scale * (pr + 1j * pi_),
                                v1=1j * self.omega * xi)

    def energy_density(self, q: QuadratureFields, integrator: fa.CellIntegrator | None = None
                       ) -> np.ndarray:
        """Time-averaged acoustic energy density (J/m^3) at quadrature points.

        ``E = |p1|^2 / (4 rho0 c0^2) + rho0 |v1|^2 / 4`` (potential plus kinetic,
        ``<a b> = Re(a conj(b))/2``); zero in a rigid capsule.
        """
        rho = self._cell_property("density")[:, None]
        kappa = 1.0 / (rho * self._cell_property("sound_speed")[:, None] ** 2)
        e = 0.25 * kappa * np.abs(q.p1) ** 2 + 0.25 * rho * np.sum(np.abs(q.v1) ** 2, axis=-1)
        return e * self.active[:, None]

    def nodal_fields(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Return derived fields at the P``degree`` nodes of each local cell (SI units).

        Returns
        -------
        nodes_m : ndarray (nc, nn, 2)
            Node positions (m).
        fields : dict
            ``xi_re, xi_im, v1_re, v1_im`` (nc, nn, 2); ``p1_re, p1_im, p1_abs, p1_rms,
            energy_density`` (nc, nn).
        """
        loc = self._require_solution()
        lay = self.layout
        k = self.degree
        xr = lay.fields["xi_re"].cell_values(loc) * self.amplitude
        xi_ = lay.fields["xi_im"].cell_values(loc) * self.amplitude
        to_k = LagrangeTriangle(k - 1).tabulate(LagrangeTriangle(k).nodes)
        pr = np.einsum("mn,cn->cm", to_k, lay.fields["p_re"].cell_values(loc)[..., 0])
        pi_ = np.einsum("mn,cn->cm", to_k, lay.fields["p_im"].cell_values(loc)[..., 0])
        pr, pi_ = pr * self.pressure_scale, pi_ * self.pressure_scale
        rho = self._cell_property("density")[:, None]
        kappa = 1.0 / (rho * self._cell_property("sound_speed")[:, None] ** 2)
        w = self.omega
        pabs = np.hypot(pr, pi_)
        energy = (0.25 * kappa * pabs**2
                  + 0.25 * rho * w**2 * np.sum(xr**2 + xi_**2, axis=-1)) * self.active[:, None]
        nodes = self.integrator.node_coordinates("xi_re") * self.length_scale
        return nodes, {"xi_re": xr, "xi_im": xi_, "v1_re": -w * xi_, "v1_im": w * xr,
                       "p1_re": pr, "p1_im": pi_, "p1_abs": pabs,
                       "p1_rms": pabs / np.sqrt(2.0), "energy_density": energy}

    def pressure_max(self, exclude_wall_strip: bool = False) -> float:
        """Max of ``|p1|`` over the pressure nodes (Pa, collective).

        With ``exclude_wall_strip`` only the cells of B' (not ``WALL_STRIP``) count: the
        corners, where the wall conditions (3.2) and (3.3) meet, carry a local pressure
        spike (a few times the bulk amplitude within the Stokes layer) that this leaves out.
        """
        loc = self._require_solution()
        f = self.layout.fields
        pr = loc[f["p_re"].cell_local]
        pi_ = loc[f["p_im"].cell_local]
        act = self.active.copy()
        if exclude_wall_strip:
            act &= self.mesh.cell_region != labels.WALL_STRIP
        act = act[:, None]
        val = float(np.max(np.hypot(pr, pi_) * act)) if pr.size else 0.0
        return self.comm.tompi4py().allreduce(val, op=MPI.MAX) * self.pressure_scale

    def mean_energy_density(self) -> float:
        """Area mean of the time-averaged energy density over the fluid (J/m^3, collective)."""
        q = self.quadrature_fields()
        ci = self.integrator
        e = self.energy_density(q)
        area = ci.integrate(np.repeat(self.active[:, None].astype(float), ci.nq, axis=1))
        return ci.integrate(e) / area

    def point_values(self, points_m) -> tuple[np.ndarray, np.ndarray]:
        """``xi`` (npts, 2) and ``p1`` (npts,) at physical points (m), complex (collective).

        Every rank gets the values (:class:`~pcaps.fem.points.PointLocator`).
        """
        loc = self._require_solution()
        pts = np.atleast_2d(np.asarray(points_m, float)) / self.length_scale
        try:
            where = PointLocator(self.mesh, pts)
        except ValueError as err:
            raise ValueError(f"point_values: {err} (x {self.length_scale:g} m)") from None
        f = self.layout.fields
        vals = [where.evaluate(f[name], loc) for name in FIELDS]
        xi = self.amplitude * (vals[0] + 1j * vals[1])
        p1 = self.pressure_scale * (vals[2][:, 0] + 1j * vals[3][:, 0])
        return xi, p1

    @property
    def dofs(self) -> int:
        """Global number of unknowns."""
        return self.layout.global_size

    def release_factorization(self) -> None:
        """Free the LU factors (collective); the solution stays, a later solve refactors.

        For a caller that needs the field but no further solve: the factors of the
        complex system are the largest object of a run.
        """
        if self.lu is not None:
            self.lu.destroy()
            self.lu = None

    def destroy(self) -> None:
        """Free the factorization, the matrices and the layout (collective)."""
        solvers.destroy(self.lu, self.solution)
        self.op.destroy()
        self.layout.destroy()
        self.lu = self.solution = None


def problem_from_scene(scene, mesh, length_scale_m: float, prefix: str = "acoustics_",
                       moving_cells: np.ndarray | None = None) -> AcousticProblem:
    """Build the :class:`AcousticProblem` of a scene on ``mesh`` (collective).

    Frequency ``drive.frequency_Hz`` (default resonance ``c_out / (2 L)``), amplitude
    ``drive.amplitude_m``, phase ``drive.phase_rad``, fluids ``fluid.inner/outer.*``;
    ``capsule.kind = "rigid"`` removes the inner region (no-slip, zero displacement).
    ``moving_cells``: see :class:`AcousticProblem`.
    """
    kind = scene["capsule.kind"]
    outer = Fluid.from_scene(scene, "outer")
    inner = Fluid.from_scene(scene, "inner") if kind == "elastic" else None
    degree = 3 if int(scene["mesh.order"]) >= 3 else 2
    return AcousticProblem(mesh, length_scale_m, outer, inner,
                           omega=float(scene.derived["omega_rad_s"]),
                           amplitude_m=float(scene["drive.amplitude_m"]),
                           phase_rad=float(scene["drive.phase_rad"]),
                           rigid=(kind == "rigid"), degree=degree, prefix=prefix,
                           moving_cells=moving_cells)
