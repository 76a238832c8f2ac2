"""Second-order time-averaged flow: Lagrangian mean velocity and pressure on B'.

The slow-time-scale problem of section 2.2 of the paper, eqs (2.10)-(2.11), in the weak
form (3.4)-(3.5) with no-slip on the outer boundary of B' (3.10) and pressure point
constraints (3.11).  The membrane is held fixed here (zero or rigidly rotating
interface velocity); its elastic response is the membrane issue's.

Time-averaged stress (2.11)
---------------------------
``<P2> = -<p2> I + mu (grad <v2> + grad <v2>^T) + S^a`` with the acoustic part
(``lambda = mu_b - 2/3 mu``, ``v1 = i omega xi``, ``<a b> = Re(a conj(b)) / 2``)

``S^a = - mu <grad v1 . grad xi + grad xi^T . grad v1^T> - lambda <grad xi^T : grad v1> I
+ <P1(xi) . [(div xi) I - grad xi^T]>``,

``grad xi[a, b] = d xi_a / d x_b``, and the sign-corrected first-order stress of
DESIGN.md point 0 in its mixed form (point 0b),
``P1 = -beta p1 I + i omega mu (grad xi + grad xi^T)``,
``beta = 1 + i omega lambda / (rho0 c0^2)``, with ``div xi = -p1 / (rho0 c0^2)`` wherever
(2.11) needs the divergence (the P2 pressure of the mixed first-order solution, not the
divergence of the P3 displacement).  All coefficients are those of the cell's phase.

Weak form (3.4)-(3.5)
---------------------
Find ``(v, p)`` (P3 vector, P2 discontinuous across the membrane) on the active cells
(B' = INNER + OUTER; WALL_STRIP cells are left out and their DOFs carry identity rows)
such that for all ``(w, q)``

``int 2 mu eps(v) : eps(w) - int p div w = -int S^a : grad w + int_C f . w + int b . w``,
``-int q div v = 0``.

``S^a : grad w`` is integrated region by region (``CellIntegrator.flux``), so the jump of
``S^a`` across the membrane acts on it; the viscous part is the ``SYMGRAD`` matrix.

Fixed membrane and the traction jump it carries
-----------------------------------------------
With the interface velocity prescribed, the residual of the unconstrained momentum
equation at the interface DOFs is the reaction: integrating by parts region by region,
``R(w) = int <P2> : grad w = -int_C Delta f . w dl`` with
``Delta f = (<P2_out> - <P2_in>) . n`` (``n`` outward; the paper's section 4.3).  Its L2
projection onto the P3 curve space is ``Delta f^a`` (``Delta f^s = 0`` for a membrane at
rest), and the acoustic moment about the capsule centre ``x_c`` is read exactly as
``M^a = e_z . int_C (x - x_c) x Delta f^a dl = -R(e_z x (x - x_c))``.  A fixed membrane
leaves the inner pressure level free (a uniform inner pressure changes ``Delta f`` by a
uniform normal load and nothing else): it is pinned at the inner node nearest to the
centre, and reported normal loads have their curve mean removed.

Scaled units (DESIGN.md 1.5)
----------------------------
Lengths in the mesh unit ``l = length_scale_m``, stresses in ``S0 = stress_scale_Pa``,
viscosities in ``mu_ref`` (the outer fluid), velocities in ``U = S0 l / mu_ref``.

Solver
------
Options prefix ``streaming_`` (:data:`SOLVERS`).  ``solver="lu"``: MUMPS.
``solver="schur"``: FGMRES (rtol 1e-12) with ``PCFIELDSPLIT`` Schur (splits ``v`` | ``p``
from :meth:`Layout.field_is`, the velocity split with block size 2), upper
factorization, Schur preconditioner ``-M_p / mu`` (pressure mass scaled by the phase's
viscosity, applied by LU), velocity block by LU.  ``solver="schur-krylov"``: the same,
with the velocity block solved by an inner CG to rtol 1e-6 preconditioned by hypre
BoomerAMG (GAMG where PETSc has no hypre; the rigid-body modes are composed on the
velocity index set as its near null space), since one AMG cycle is not enough for P3
(REFERENCES.md).  The outer iterations and the summed inner ones are
:attr:`StreamingSolution.iterations` / ``inner_iterations``.  Every default can be
overridden on the command line (``-streaming_fieldsplit_v_ksp_rtol 1e-8``,
``-streaming_fieldsplit_v_pc_type gamg`` ...); the defaults are put into the options
database only until the first solve, so problems with other presets and the same prefix
do not inherit them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.physics.membrane import outward_normal

#: linear-solver presets of :class:`StreamingProblem` (module docstring, "Solver")
SOLVERS = ("lu", "schur", "schur-krylov")


def _mean(a: np.ndarray, b: np.ndarray, subscripts: str) -> np.ndarray:
    """Time average ``<a b> = Re(a conj(b)) / 2`` of a contraction given by ``subscripts``."""
    return 0.5 * np.real(np.einsum(subscripts, a, np.conj(b)))


def acoustic_stress(grad_xi: np.ndarray, p1: np.ndarray, omega: float, mu, mu_b,
                    bulk_modulus) -> np.ndarray:
    """Return the acoustic part ``S^a`` of the time-averaged stress (2.11), SI units.

    Parameters
    ----------
    grad_xi : ndarray (..., 2, 2), complex
        ``d xi_a / d x_b`` of the displacement amplitude.
    p1 : ndarray (...), complex
        Pressure amplitude (Pa) of the mixed first-order solution; ``-p1 / (rho0 c0^2)``
        replaces ``div xi`` (DESIGN.md 0b).
    omega : float
        Angular frequency (rad/s).
    mu, mu_b, bulk_modulus : float or ndarray broadcastable to (...)
        Shear and bulk viscosity (Pa s) and ``rho0 c0^2`` (Pa) of the local phase.

    Returns
    -------
    ndarray (..., 2, 2), real
        ``S^a[a, b]``; ``S^a : grad w`` is its action on a test function.
    """
    g = np.asarray(grad_xi, complex)
    p1 = np.asarray(p1, complex)
    mu = np.asarray(mu, float)[..., None, None]
    lam = np.asarray(mu_b, float)[..., None, None] - 2.0 / 3.0 * mu
    kb = np.asarray(bulk_modulus, float)[..., None, None]
    eye = np.eye(2)
    gv = 1j * omega * g                                   # grad v1
    # <grad v1 . grad xi> (second line of (2.11), first two terms)
    m = _mean(gv, g, "...ik,...kj->...ij")
    visc = -mu * (m + np.swapaxes(m, -1, -2))
    visc = visc - lam * np.trace(m, axis1=-2, axis2=-1)[..., None, None] * eye
    # P1 . [(div xi) I - grad xi^T] with the mixed pressure (DESIGN.md 0, 0b)
    beta = 1.0 + 1j * omega * lam / kb
    pp = p1[..., None, None]
    sym = g + np.swapaxes(g, -1, -2)
    stress1 = -beta * pp * eye + 1j * omega * mu * sym
    cof = -(pp / kb) * eye - np.swapaxes(g, -1, -2)
    return visc + _mean(stress1, cof, "...ik,...kj->...ij")


@dataclass(frozen=True)
class Phase:
    """Material of one phase for the streaming problem (SI).

    Parameters
    ----------
    viscosity : float
        mu (Pa s).
    bulk_viscosity : float
        mu_b (Pa s).
    bulk_modulus : float
        rho0 c0^2 (Pa).
    """

    viscosity: float
    bulk_viscosity: float
    bulk_modulus: float


def acoustic_stress_of(problem, integrator: fa.CellIntegrator) -> np.ndarray:
    """``S^a`` (2.11) of a solved :class:`~pcaps.physics.acoustics.AcousticProblem` (Pa).

    ``integrator`` is the streaming problem's cell integrator: the acoustic fields are
    evaluated with the same rule on the same mesh, so the points coincide (local).
    """
    ci = fa.CellIntegrator(problem.layout, integrator.degree)
    q = problem.quadrature_fields(ci)
    inner = problem.inner_cells[:, None]

    def prop(name: str) -> np.ndarray:
        return np.where(inner, getattr(problem.inner, name), getattr(problem.outer, name))

    stress = acoustic_stress(q.grad_xi, q.p1, problem.omega, prop("viscosity"),
                             prop("bulk_viscosity"), prop("bulk_modulus"))
    return stress * problem.active[:, None, None, None]


class _Integrator(fa.CellIntegrator):
    """A cell integrator that remembers its degree (to rebuild it on another layout)."""

    def __init__(self, layout, degree: int):
        super().__init__(layout, degree)
        self.degree = degree


@dataclass
class StreamingSolution:
    """Result of one streaming solve (SI units; per-rank local arrays where noted).

    Attributes
    ----------
    local : ndarray
        Local solution array (scaled units).
    v_max_m_s : float
        Max of ``|<v2>|`` over the velocity nodes of B'.
    moment_N : float
        ``M^a`` about the capsule centre, per unit length (N), from the reaction.
    force_N_m : ndarray (2,)
        Net traction-jump force ``int_C Delta f dl`` per unit length (N/m).
    iterations : int
        Outer Krylov iterations (0 for LU).
    solve_s : float
        Solve time (for the first solve of a problem, including the set-up of the
        solver: factorizations, AMG hierarchy).
    inner_iterations : int
        ``solver="schur-krylov"``: velocity-block Krylov iterations summed over the outer
        iterations of this solve (0 otherwise).
    inner_solves : int
        Number of velocity-block solves of this solve (``schur-krylov``).
    """

    local: np.ndarray
    v_max_m_s: float
    moment_N: float
    force_N_m: np.ndarray
    iterations: int
    solve_s: float
    reaction: PETSc.Vec | None = None
    inner_iterations: int = 0
    inner_solves: int = 0


class StreamingProblem:
    """The time-averaged second-order flow (3.4)-(3.5), (3.10)-(3.11) (collective).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        Mesh in units of ``length_scale_m``.
    length_scale_m : float
        Mesh unit (m).
    outer, inner : Phase
        Materials; ``inner`` defaults to ``outer``.
    interface : {"fixed", "free"}
        ``"fixed"``: the interface velocity is prescribed (zero, or a rigid rotation);
        ``"free"``: the membrane load is given (``interface_traction`` of :meth:`solve`).
    rigid : bool
        The capsule is a rigid body: INNER cells are left out (implies ``"fixed"``).
    include_wall_strip : bool
        Solve on all of B (B' = B), e.g. for Rayleigh streaming.
    stress_scale_Pa : float
        Stress unit ``S0``.
    degree : int
        Velocity degree (pressure ``degree - 1``).
    quadrature_degree : int or None
        Rule exactness (default ``2 degree + 4``).
    solver : {"lu", "schur", "schur-krylov"}
        Preset of the linear solver (options prefix ``prefix``; module docstring).
    center_m : sequence or None
        Capsule centre for moments and rotation (default: the centroid of the INNER cells,
        or the interface nodes for a rigid body).
    """

    def __init__(self, mesh, length_scale_m: float, outer: Phase, inner: Phase | None = None,
                 interface: str = "fixed", rigid: bool = False,
                 include_wall_strip: bool = False, stress_scale_Pa: float = 1.0,
                 degree: int = 3, quadrature_degree: int | None = None,
                 solver: str = "lu", prefix: str = "streaming_", center_m=None):
        if interface not in ("fixed", "free"):
            raise ValueError(f"StreamingProblem: interface must be 'fixed' or 'free', "
                             f"got {interface!r}")
        if solver not in SOLVERS:
            raise ValueError(f"StreamingProblem: solver must be one of {', '.join(SOLVERS)}, "
                             f"got {solver!r}")
        self.mesh = mesh
        self.comm = mesh.comm
        self.length_scale = float(length_scale_m)
        self.outer = outer
        self.inner = inner if inner is not None else outer
        self.rigid = bool(rigid)
        self.interface = "fixed" if rigid else interface
        self.stress_scale = float(stress_scale_Pa)
        self.mu_ref = float(outer.viscosity)
        self.velocity_scale = self.stress_scale * self.length_scale / self.mu_ref
        self.degree = degree
        self.prefix = prefix
        self.solver = solver
        self.layout = Layout(mesh, [FieldSpec("v", degree, 2),
                                    FieldSpec("p", degree - 1, 1, discontinuous=True)])
        self.integrator = _Integrator(self.layout, quadrature_degree or 2 * degree + 4)
        region = mesh.cell_region
        self.inner_cells = region == labels.INNER
        active = np.ones(mesh.num_cells, bool)
        if not include_wall_strip:
            active &= region != labels.WALL_STRIP
        if self.rigid:
            active &= ~self.inner_cells
        self.active = active
        mcomm = self.comm.tompi4py()
        self.has_capsule = bool(mcomm.allreduce(int(self.inner_cells.sum())) > 0)
        self.center = self._center(center_m)
        self.timings = {"assembly_s": 0.0, "factorization_s": 0.0, "solve_s": 0.0}
        self._assemble()
        self.ksp: PETSc.KSP | None = None
        self._defaults: list[str] = []
        self._inner = {"solves": 0, "iterations": 0}

    # -- set-up -----------------------------------------------------------------------
    def _center(self, center_m) -> np.ndarray:
        """Given centre, or the area centroid of the INNER region (collective)."""
        if center_m is not None:
            return np.asarray(center_m, float) / self.length_scale
        if not self.has_capsule:
            return np.zeros(2)
        ci = self.integrator
        xq, _, _ = ci.geometry()
        ind = np.repeat(self.inner_cells[:, None].astype(float), ci.nq, axis=1)
        area = ci.integrate(ind)
        return np.array([ci.integrate(ind * xq[..., 0]), ci.integrate(ind * xq[..., 1])]) / area

    def _viscosity(self) -> np.ndarray:
        """Scaled viscosity per cell (zero on inactive cells)."""
        mu = np.where(self.inner_cells, self.inner.viscosity, self.outer.viscosity)
        return mu / self.mu_ref * self.active

    def _owned_mask(self) -> np.ndarray:
        owned = np.zeros(self.layout.local_size, dtype=bool)
        owned[self.layout.owned_local] = True
        return owned

    def _used_dofs(self) -> np.ndarray:
        """Local flags of the DOFs touched by an active cell on any rank (collective)."""
        lay = self.layout
        used = np.zeros(lay.local_size)
        for name in ("v", "p"):
            used[lay.fields[name].cell_local[self.active].ravel()] = 1.0
        vec = lay.create_vec()
        lay.local_to_global_add(used, vec)
        out = lay.global_to_local(vec) > 0
        vec.destroy()
        return out

    def _nearest(self, field: str, cells: np.ndarray, point) -> np.ndarray:
        """Owned local DOF of ``field`` in ``cells`` nearest to ``point`` (one rank, collective)."""
        fld = self.layout.fields[field]
        xn = self.integrator.node_coordinates(field)[cells].reshape(-1, 2)
        dofs = fld.cell_local[cells].ravel()
        dist = np.linalg.norm(xn - np.asarray(point, float), axis=1)
        dist = np.where(self._owned_mask()[dofs], dist, np.inf)
        best = int(np.argmin(dist)) if len(dist) else -1
        dmin = float(dist[best]) if best >= 0 else np.inf
        mcomm = self.comm.tompi4py()
        gmin = mcomm.allreduce(dmin, op=MPI.MIN)
        winner = mcomm.allreduce(mcomm.rank if dmin == gmin else mcomm.size, op=MPI.MIN)
        if mcomm.rank == winner and best >= 0:
            return np.array([dofs[best]], dtype=np.int32)
        return np.zeros(0, dtype=np.int32)

    def _assemble(self) -> None:
        t0 = time.perf_counter()
        lay, ci = self.layout, self.integrator
        v, p = lay.fields["v"], lay.fields["p"]
        act = self.active
        mu = self._viscosity()
        owned = self._owned_mask()
        used = self._used_dofs()
        idle = np.flatnonzero(owned & ~used)
        idle_g = lay.local_to_global[idle].astype(np.int32)[:, None]
        self._idle_local = idle
        vg, pg = v.cell_global[act], p.cell_global[act]
        blocks = [(vg, vg), (vg, pg), (pg, vg), (pg, pg), (idle_g, idle_g)]
        ones = np.ones((len(idle), 1))
        # (3.5): 2 mu eps(v) : eps(w) - p div w; (3.4): -q div v (sign kept symmetric)
        vals = [ci.matrix(fa.SYMGRAD, "v", "v", mu)[act], ci.matrix(fa.GRAD, "v", "p")[act],
                ci.matrix(fa.DIV, "p", "v")[act], ci.matrix(fa.MASS, "p", "p", 0.0)[act], ones]
        self._coo = fa.CooMatrix(lay, blocks)
        self.operator = self._coo.assemble(vals)
        # Schur preconditioner: -M_p / mu of the phase (DESIGN.md 3)
        inv_mu = np.divide(1.0, mu, out=np.zeros_like(mu), where=mu > 0)
        # (full size with a diagonal everywhere: constrained rows become identity rows;
        # its pressure block is extracted when the solver is set up)
        diag_l = lay.owned_local
        diag_g = lay.local_to_global[diag_l].astype(np.int32)[:, None]
        diag_v = np.zeros((len(diag_l), 1))
        diag_v[np.isin(diag_l, idle), 0] = 1.0
        self._schur_coo = fa.CooMatrix(lay, [(pg, pg), (diag_g, diag_g)])
        self.schur_pre = self._schur_coo.assemble(
            [ci.matrix(fa.MASS, "p", "p", -inv_mu)[act], diag_v])
        # constraints: no-slip on the boundary of B' (3.10), the interface (fixed),
        # pressure points (3.11)
        tags = list(labels.WALLS) + [labels.BPRIME_BOUNDARY]
        vdofs = [lay.boundary_dofs("v", tags)]
        if self.interface == "fixed" and self.has_capsule:
            vdofs.append(lay.boundary_dofs("v", [labels.INTERFACE]))
        self._velocity_bc = np.unique(np.concatenate(vdofs)).astype(np.int32)
        self._interface_v = np.unique(lay.boundary_dofs("v", [labels.INTERFACE]))
        outer_cells = act & ~self.inner_cells
        lo = self._global_corner()
        pins = [self._nearest("p", outer_cells, lo)]
        if self.interface == "fixed" and self.has_capsule and not self.rigid:
            pins.append(self._nearest("p", act & self.inner_cells, self.center))
        self._pressure_pins = np.concatenate(pins).astype(np.int32)
        # pressure levels: one per region the fixed velocity isolates.  LU pins them at
        # points (3.11); the Krylov solver uses the null space instead (a point pin is a
        # weak, local constraint that leaves the level ill-conditioned) and shifts the
        # levels to the pinned values after the solve.
        p_cells = lay.fields["p"].cell_local
        if self.interface == "fixed":
            regions = [act & ~self.inner_cells]
            if self.has_capsule and not self.rigid:
                regions.append(act & self.inner_cells)
        else:
            regions = [act]
        self._levels = []
        for cells in regions:
            ind = np.zeros(lay.local_size)
            ind[p_cells[cells].ravel()] = 1.0
            self._levels.append(ind)
        pinned = self._pressure_pins if self.solver == "lu" else np.zeros(0, np.int32)
        self._bc_local = np.unique(np.concatenate([self._velocity_bc, pinned]))
        rows = lay.local_to_global[self._bc_local[owned[self._bc_local]]].astype(np.int32)
        self._rows = rows
        self.matrix = self.operator.duplicate(copy=True)
        self.matrix.zeroRowsColumns(rows, 1.0)
        self.schur_pre.zeroRowsColumns(rows, 1.0)
        self.timings["assembly_s"] += time.perf_counter() - t0

    def _global_corner(self) -> np.ndarray:
        """Lower-left corner of the active region (the pressure point P of (3.11))."""
        xn = self.integrator.node_coordinates("p")[self.active].reshape(-1, 2)
        loc = xn.min(axis=0) if len(xn) else np.full(2, np.inf)
        out = np.zeros(2)
        self.comm.tompi4py().Allreduce(loc, out, op=MPI.MIN)
        return out

    # -- solver -----------------------------------------------------------------------
    def _set_default(self, key: str, value: str) -> None:
        """Put a preset value into the options database unless the user gave one.

        The keys set here are removed again after the first solve (when every sub-solver
        has read them), so that another problem with the same prefix and another preset
        is not configured by this one's defaults.
        """
        opts = PETSc.Options()
        if not opts.hasName(self.prefix + key):
            opts[self.prefix + key] = value
            self._defaults.append(self.prefix + key)

    def _clear_defaults(self) -> None:
        opts = PETSc.Options()
        for key in self._defaults:
            opts.delValue(key)
        self._defaults = []

    def _velocity_near_nullspace(self, is_v: PETSc.IS) -> PETSc.NullSpace:
        """Rigid-body modes ``(1, 0), (0, 1), (-y, x)`` on the velocity DOFs (collective).

        Composed on the velocity index set as ``"nearnullspace"``, so that PCFIELDSPLIT
        attaches it to the velocity block (used by GAMG's smoothed aggregation).
        """
        lay = self.layout
        fld = lay.fields["v"]
        xn = self.integrator.node_coordinates("v")              # (nc, nn, 2)
        nn = xn.shape[1]
        coords = np.zeros((lay.local_size, 2))
        comp = np.zeros(lay.local_size, dtype=int)
        dofs = fld.cell_local.reshape(-1, nn, 2)
        for c in range(2):
            coords[dofs[..., c].ravel()] = xn.reshape(-1, 2)
            comp[dofs[..., c].ravel()] = c
        x = coords - self.center
        modes = [(comp == 0).astype(float), (comp == 1).astype(float),
                 np.where(comp == 0, -x[:, 1], x[:, 0])]
        vecs = []
        for m in modes:
            full = lay.create_vec()
            full.zeroEntries()
            lay.local_to_global_insert(m, full)
            sub = full.getSubVector(is_v)
            vec = sub.copy()
            full.restoreSubVector(is_v, sub)
            full.destroy()
            vecs.append(vec)
        # orthonormalize (MatNullSpaceCreate wants orthonormal vectors)
        for i, v in enumerate(vecs):
            for w in vecs[:i]:
                v.axpy(-v.dot(w), w)
            v.normalize()
        return PETSc.NullSpace().create(vectors=vecs, comm=self.comm)

    def _velocity_defaults(self) -> tuple[tuple[str, str], ...]:
        """Preset options of the velocity block (``fieldsplit_v_``) of the Schur solvers."""
        if self.solver == "schur":
            return (("ksp_type", "preonly"), ("pc_type", "lu"),
                    ("pc_factor_mat_solver_type", "mumps"))
        # "schur-krylov": an inner Krylov solve to a relative tolerance (one AMG cycle is
        # not enough for P3: REFERENCES.md, solver facts), AMG-preconditioned CG
        # BoomerAMG with its defaults (Falgout coarsening, classical interpolation):
        # on the wall-graded anisotropic scene meshes it beat HMIS/ext+i (2x fewer inner
        # iterations) and GAMG with the rigid-body near null space (3x), which is the
        # fallback where PETSc has no hypre; rtol 1e-4 instead of 1e-6 costs 1.5x outer
        # iterations there (docs/results/streaming_solvers.json)
        amg = (("pc_type", "hypre"), ("pc_hypre_type", "boomeramg")) \
            if PETSc.Sys.hasExternalPackage("hypre") else (("pc_type", "gamg"),)
        return (("ksp_type", "cg"), ("ksp_rtol", "1e-6"), ("ksp_atol", "1e-50"),
                ("ksp_max_it", "500"), ("ksp_norm_type", "unpreconditioned"), *amg)

    def _ensure_ksp(self) -> PETSc.KSP:
        if self.ksp is not None:
            return self.ksp
        if self.solver == "lu":
            self.ksp = fa.direct_solver(self.matrix, self.prefix, self.comm)
            return self.ksp
        ksp = PETSc.KSP().create(comm=self.comm)
        ksp.setOptionsPrefix(self.prefix)
        ksp.setOperators(self.matrix)
        ksp.setType("fgmres")
        ksp.setTolerances(rtol=1e-12, atol=1e-50, max_it=1000)
        ksp.setGMRESRestart(200)
        vecs = []
        for ind in self._levels:
            vec = self.layout.create_vec()
            vec.zeroEntries()
            self.layout.local_to_global_insert(ind, vec)
            vec.normalize()
            vecs.append(vec)
        self._nullspace = PETSc.NullSpace().create(vectors=vecs, comm=self.comm)
        self.matrix.setNullSpace(self._nullspace)
        pc = ksp.getPC()
        pc.setType("fieldsplit")
        is_v = self.layout.field_is("v")
        is_v.setBlockSize(2)
        self._is = (is_v, self.layout.field_is("p"))
        if self.solver == "schur-krylov":
            self._near_null = self._velocity_near_nullspace(is_v)
            is_v.compose("nearnullspace", self._near_null)
        pc.setFieldSplitIS(("v", self._is[0]), ("p", self._is[1]))
        pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
        pc.setFieldSplitSchurFactType(PETSc.PC.SchurFactType.UPPER)
        self._schur_sub = self.schur_pre.createSubMatrix(self._is[1], self._is[1])
        pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, self._schur_sub)
        for key, val in self._velocity_defaults():
            self._set_default("fieldsplit_v_" + key, val)
        for key, val in (("fieldsplit_p_ksp_type", "preonly"), ("fieldsplit_p_pc_type", "lu"),
                         ("fieldsplit_p_pc_factor_mat_solver_type", "mumps")):
            self._set_default(key, val)
        ksp.setFromOptions()
        ksp.setUp()
        self._inner = {"solves": 0, "iterations": 0}
        sub = pc.getFieldSplitSubKSP()[0]
        self._velocity_ksp = sub
        if self.solver == "schur-krylov":
            def count(k, it, rnorm, state=self._inner):
                if it == 0:
                    state["solves"] += 1
                else:
                    state["iterations"] += 1
            sub.setMonitor(count)
        self.ksp = ksp
        return ksp

    # -- right-hand side ------------------------------------------------------------
    def _forcing(self, stress_Pa, body_force, interface_traction) -> PETSc.Vec:
        lay, ci = self.layout, self.integrator
        v = lay.fields["v"]
        act = self.active[:, None, None, None]
        parts = []
        if stress_Pa is not None:
            # -int S^a : grad w, region by region (3.5) with (2.11)
            s_hat = np.asarray(stress_Pa, float) / self.stress_scale * act
            parts.append((v.cell_local, -ci.flux("v", s_hat)))
        if body_force is not None:
            xq, _, _ = ci.geometry()
            b = np.asarray(body_force(xq * self.length_scale), float)
            b = b * self.length_scale / self.stress_scale * self.active[:, None, None]
            parts.append((v.cell_local, ci.source("v", b)))
        if interface_traction is not None:
            cu = fa.CurveIntegrator(lay, ci.degree)
            xq, _, tangent = cu.geometry()
            f = np.asarray(interface_traction(xq * self.length_scale, outward_normal(tangent)),
                           float) / self.stress_scale
            parts.append((cu.local_dofmap("v"), cu.source("v", f)))
        return fa.assemble_vector(lay, parts)

    def _boundary_values(self, boundary_velocity, interface_velocity, pressure_value
                         ) -> np.ndarray:
        lay, ci = self.layout, self.integrator
        ell, U = self.length_scale, self.velocity_scale
        full = np.zeros(lay.local_size)
        if boundary_velocity is not None:
            ci.interpolate("v", lambda x: np.asarray(boundary_velocity(x * ell)) / U, full)
        vals = np.zeros(lay.local_size)
        vals[self._velocity_bc] = full[self._velocity_bc]
        if interface_velocity is not None and self.interface == "fixed":
            tmp = ci.interpolate("v", lambda x: np.asarray(interface_velocity(x * ell)) / U)
            vals[self._interface_v] = tmp[self._interface_v]
        if pressure_value is not None and len(self._pressure_pins):
            inside = np.repeat(self.inner_cells[:, None], lay.fields["p"].cell_local.shape[1],
                               axis=1)
            tmp = ci.interpolate("p", lambda x: np.asarray(
                pressure_value(x * ell, inside.astype(float))) / self.stress_scale)
            vals[self._pressure_pins] = tmp[self._pressure_pins]
        return vals

    def rotation(self, omega_rad_s: float) -> Callable[[np.ndarray], np.ndarray]:
        """Rigid rotation ``Omega e_z x (x - x_c)`` (m/s) about the capsule centre."""
        c = self.center * self.length_scale

        def vel(x: np.ndarray) -> np.ndarray:
            d = x - c
            return omega_rad_s * np.stack([-d[..., 1], d[..., 0]], axis=-1)

        return vel

    # -- solve ------------------------------------------------------------------------
    def solve(self, stress_Pa: np.ndarray | None = None,
              body_force: Callable | None = None,
              interface_traction: Callable | None = None,
              boundary_velocity: Callable | None = None,
              interface_velocity: Callable | None = None,
              pressure_value: Callable | None = None) -> StreamingSolution:
        """Solve (3.4)-(3.5) (collective).

        Parameters
        ----------
        stress_Pa : ndarray (nc, nq, 2, 2) or None
            Acoustic stress ``S^a`` (2.11) at this problem's quadrature points (Pa).
        body_force : callable or None
            ``b(x_m) -> (..., 2)`` (N/m^3), for manufactured solutions.
        interface_traction : callable or None
            ``f(x_m, n) -> (..., 2)`` (Pa): the membrane load of (3.5) (free interface).
        boundary_velocity : callable or None
            ``v(x_m)`` (m/s) on the boundary of B' (default no-slip (3.10)).
        interface_velocity : callable or None
            Prescribed membrane velocity (m/s), e.g. :meth:`rotation`; default zero.
        pressure_value : callable or None
            ``p(x_m, inside) -> (..., 1)`` (Pa) at the pressure points (default 0).
        """
        t0 = time.perf_counter()
        forcing = self._forcing(stress_Pa, body_force, interface_traction)
        xbc_local = self._boundary_values(boundary_velocity, interface_velocity,
                                          pressure_value)
        lift = xbc_local.copy()
        if self.solver != "lu":            # levels are set after the solve, not lifted
            lift[self._pressure_pins] = 0.0
        xbc = self.layout.create_vec()
        xbc.zeroEntries()
        self.layout.local_to_global_insert(lift, xbc)
        rhs = forcing.duplicate()
        self.operator.mult(xbc, rhs)
        rhs.aypx(-1.0, forcing)                 # forcing - A x_bc
        r0 = rhs.getOwnershipRange()[0]
        rhs.getArray()[self._rows - r0] = xbc.getArray(readonly=True)[self._rows - r0]
        self.timings["assembly_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ksp = self._ensure_ksp()
        x = self.layout.create_vec()
        inner0 = dict(self._inner)
        fa.solve(ksp, rhs, x)
        self._clear_defaults()
        elapsed = time.perf_counter() - t0
        self.timings["solve_s"] += elapsed
        if self.solver != "lu":
            self._shift_levels(x, xbc_local)
        # reaction: R(w) = A x - forcing at the interface velocity DOFs
        reaction = forcing.duplicate()
        self.operator.mult(x, reaction)
        reaction.axpy(-1.0, forcing)
        local = self.layout.global_to_local(x)
        res = StreamingSolution(local=local, v_max_m_s=self.velocity_max(local),
                                moment_N=0.0, force_N_m=np.zeros(2),
                                iterations=ksp.getIterationNumber() if self.solver != "lu"
                                else 0, solve_s=elapsed, reaction=reaction,
                                inner_iterations=self._inner["iterations"]
                                - inner0["iterations"],
                                inner_solves=self._inner["solves"] - inner0["solves"])
        res.moment_N, res.force_N_m = self._moment_and_force(reaction)
        for vec in (forcing, xbc, rhs, x):
            vec.destroy()
        return res

    def _shift_levels(self, x: PETSc.Vec, targets_local: np.ndarray) -> None:
        """Shift each pressure level so that its pin takes its prescribed value."""
        lay = self.layout
        loc = lay.global_to_local(x)
        owned = self._owned_mask()
        shift = np.zeros(lay.local_size)
        mcomm = self.comm.tompi4py()
        for ind in self._levels:
            pins = [d for d in self._pressure_pins if ind[d] > 0 and owned[d]]
            mine = np.array([targets_local[pins[0]] - loc[pins[0]], 1.0]) if pins \
                else np.zeros(2)
            tot = np.zeros(2)
            mcomm.Allreduce(mine, tot, op=MPI.SUM)
            if tot[1] > 0:
                shift += ind * tot[0] / tot[1]
        vec = lay.create_vec()
        vec.zeroEntries()
        lay.local_to_global_insert(shift, vec)
        x.axpy(1.0, vec)
        vec.destroy()

    def velocity_max(self, local: np.ndarray) -> float:
        """Max ``|<v2>|`` over the velocity nodes of the active cells (m/s, collective)."""
        vals = self.layout.fields["v"].cell_values(local)[self.active]
        m = float(np.max(np.linalg.norm(vals, axis=-1))) if vals.size else 0.0
        return self.comm.tompi4py().allreduce(m, op=MPI.MAX) * self.velocity_scale

    def _moment_and_force(self, reaction: PETSc.Vec) -> tuple[float, np.ndarray]:
        """``M^a`` and ``int Delta f dl`` from the reaction (exact test functions)."""
        if not self.has_capsule or self.interface != "fixed":
            return 0.0, np.zeros(2)
        lay, ci = self.layout, self.integrator
        rloc = lay.global_to_local(reaction)
        owned = self._owned_mask()
        dofs = self._interface_v[owned[self._interface_v]]
        c = self.center
        tests = [lambda x: np.stack([-(x[..., 1] - c[1]), x[..., 0] - c[0]], axis=-1),
                 lambda x: np.stack([np.ones(x.shape[:-1]), np.zeros(x.shape[:-1])], -1),
                 lambda x: np.stack([np.zeros(x.shape[:-1]), np.ones(x.shape[:-1])], -1)]
        vals = []
        for t in tests:
            w = ci.interpolate("v", t)
            vals.append(-float(np.dot(rloc[dofs], w[dofs])))
        tot = np.zeros(3)
        self.comm.tompi4py().Allreduce(np.array(vals), tot, op=MPI.SUM)
        s = self.stress_scale
        ell = self.length_scale
        return tot[0] * s * ell**2, tot[1:] * s * ell

    def traction_jump(self, solution: StreamingSolution) -> dict[str, np.ndarray]:
        """``Delta f^a`` on the membrane: L2 projection of the reaction (collective).

        Returns, at the curve quadrature points of the owned interface elements (local),
        ``points_m``, ``angle_rad`` (position angle about the centre), ``normal_Pa``
        (curve mean removed), ``normal_raw_Pa``, ``tangential_Pa`` and ``weights_m``.
        """
        lay = self.layout
        flay = Layout(self.mesh, [FieldSpec("f", self.degree, 2, support="interface")])
        cu = fa.CurveIntegrator(flay, self.integrator.degree)
        dmap = cu.dofmap("f")
        mat = fa.CooMatrix(flay, [(dmap, dmap)]).assemble([cu.matrix(fa.CURVE_MASS, "f")])
        rloc = lay.global_to_local(solution.reaction)
        floc = np.zeros(flay.local_size)
        floc[flay.fields["f"].edge_local] = -rloc[lay.fields["v"].edge_local]
        rhs = flay.create_vec()
        rhs.zeroEntries()
        flay.local_to_global_insert(floc, rhs)
        x = flay.create_vec()
        ksp = fa.direct_solver(mat, self.prefix + "traction_", self.comm)
        fa.solve(ksp, rhs, x)
        val = cu.evaluate("f", flay.global_to_local(x)) * self.stress_scale
        xq, wl, tangent = cu.geometry()
        n = outward_normal(tangent)
        fn = np.sum(val * n, axis=-1)
        ft = np.sum(val * tangent, axis=-1)
        perim = cu.integrate(np.ones_like(fn))
        mean_n = cu.integrate(fn) / perim if perim > 0 else 0.0
        d = xq - self.center
        for obj in (ksp, mat, rhs, x):
            obj.destroy()
        return {"points_m": xq * self.length_scale, "angle_rad": np.arctan2(d[..., 1], d[..., 0]),
                "normal_Pa": fn - mean_n, "normal_raw_Pa": fn, "tangential_Pa": ft,
                "weights_m": wl * self.length_scale, "vector_Pa": val}

    def pressure_at_cells(self, local: np.ndarray) -> np.ndarray:
        """Mean pressure ``<p2>`` (Pa) at the quadrature points (local)."""
        return self.integrator.evaluate("p", local)[..., 0] * self.stress_scale

    def velocity_at_cells(self, local: np.ndarray, gradient: bool = False):
        """``<v2>`` (m/s) at the quadrature points (and its gradient, 1/s) (local)."""
        U, ell = self.velocity_scale, self.length_scale
        if not gradient:
            return self.integrator.evaluate("v", local) * U
        val, grad = self.integrator.evaluate("v", local, gradient=True)
        return val * U, grad * U / ell

    def destroy(self) -> None:
        """Free the solver and matrices (collective)."""
        self._clear_defaults()
        for obj in (self.ksp, self.matrix, self.operator, self.schur_pre,
                    getattr(self, "_near_null", None), getattr(self, "_nullspace", None),
                    getattr(self, "_schur_sub", None)):
            if obj is not None:
                obj.destroy()
        for obj in getattr(self, "_is", ()):
            obj.destroy()
        self.ksp = None
