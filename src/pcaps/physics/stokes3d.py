"""Steady Stokes flow on tetrahedral meshes: Taylor-Hood P(k)/P(k-1), direct or scalable.

``-div(2 mu eps(v)) + grad p = f``, ``div v = 0`` -- the operator of the time-averaged
streaming problem of the paper (the 3-D form of its second-order Stokes equations) --
with the velocity given on tagged boundary faces.  Two solver paths, same matrix:

* ``solver="lu"``: MUMPS LU, one pressure DOF pinned to a given value (the point
  constraint of (3.11));
* ``solver="fieldsplit"``: FGMRES with a Schur-complement field split: the velocity block
  by smoothed-aggregation algebraic multigrid (GAMG) with the six rigid-body modes as its
  near-null space (one V-cycle), the Schur complement by the viscosity-weighted pressure
  mass matrix (one SOR sweep; the mass is spectrally equivalent to the Schur complement
  for Taylor-Hood, so the iteration counts do not grow with
  the mesh); the constant pressure is the operator's null space and the solution has a
  zero-mean pressure.

Options under ``prefix`` (default ``stokes3d_``) override the presets.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.fem.assemble3d import DIV, GRAD, MASS, SYMGRAD, TetIntegrator
from pcaps.fem.space import FieldSpec
from pcaps.fem.space3d import TetLayout
from pcaps.linalg.core import OptionsManager, direct_solver, solve

#: presets of the scalable path (options under the prefix win)
FIELDSPLIT_OPTIONS = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-10, "ksp_max_it": 200,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "upper", "pc_fieldsplit_schur_precondition": "a11",
    "fieldsplit_v_ksp_type": "preonly", "fieldsplit_v_pc_type": "gamg",
    "fieldsplit_v_pc_gamg_threshold": 0.02,
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "sor",
}


@dataclass
class Stokes3DResult:
    """A solve's local solution and cost."""

    local: np.ndarray
    iterations: int
    solve_s: float
    setup_s: float


class Stokes3D:
    """Taylor-Hood Stokes system on a :class:`~pcaps.mesh.tetra.TetMesh` (collective).

    Parameters
    ----------
    mesh : pcaps.mesh.tetra.TetMesh
        The mesh.
    viscosity : float or ndarray
        Dynamic viscosity, a constant or one value per local cell.
    degree : int
        Velocity degree (2 or 3); the pressure has degree ``degree - 1``.
    wall_tags : sequence of int
        ``Face Sets`` tags where the velocity is given.
    solver : str
        ``"lu"`` or ``"fieldsplit"``.
    prefix : str
        Options prefix of the KSP.
    """

    def __init__(self, mesh, viscosity=1.0, degree: int = 2, wall_tags=(1, 2, 3, 4, 5, 6),
                 solver: str = "lu", prefix: str = "stokes3d_"):
        if degree not in (2, 3):
            raise ValueError(f"Stokes3D: velocity degree 2 or 3 (Taylor-Hood), got {degree}")
        if solver not in ("lu", "fieldsplit"):
            raise ValueError(f"Stokes3D: solver must be 'lu' or 'fieldsplit', got '{solver}'")
        self.mesh, self.degree, self.solver, self.prefix = mesh, degree, solver, prefix
        self.wall_tags = tuple(wall_tags)
        self.layout = TetLayout(mesh, [FieldSpec("v", degree, 3), FieldSpec("p", degree - 1)])
        self.integrator = TetIntegrator(self.layout, 2 * degree + 1)
        mu = np.asarray(viscosity, float)
        self.viscosity = np.full(mesh.num_cells, float(mu)) if mu.ndim == 0 else mu
        t0 = time.perf_counter()
        self.mat, self.pmat = self._assemble()
        self.setup_s = time.perf_counter() - t0
        self._ksp: PETSc.KSP | None = None
        self._solved = False

    def _assemble(self):
        ci, lay = self.integrator, self.layout
        v, p = lay.fields["v"], lay.fields["p"]
        blocks = [(v.cell_global, v.cell_global), (v.cell_global, p.cell_global),
                  (p.cell_global, v.cell_global), (p.cell_global, p.cell_global)]
        avv = ci.matrix(SYMGRAD, "v", "v", self.viscosity)
        avp = ci.matrix(GRAD, "v", "p")
        apv = ci.matrix(DIV, "p", "v")
        mass = ci.matrix(MASS, "p", "p", 1.0 / self.viscosity)
        mat = fa.CooMatrix(lay, blocks, prefix=self.prefix).assemble(
            [avv, avp, apv, 0.0 * mass])
        pmat = None
        if self.solver == "fieldsplit":
            pmat = fa.CooMatrix(lay, blocks).assemble([avv, 0.0 * avp, 0.0 * apv, -mass])
        return mat, pmat

    def _rigid_body_modes(self) -> PETSc.NullSpace:
        """Return the six rigid-body motions of the owned velocity DOFs (collective)."""
        lay = self.layout
        v = lay.fields["v"]
        xn = self.integrator.node_coordinates("v")                     # (nc, nn, 3)
        pos = np.zeros(lay.local_size)
        pos[v.cell_local.ravel()] = xn.reshape(-1)                     # x, y, z per node
        owned = np.zeros(lay.local_size, bool)
        owned[lay.owned_local] = True
        sel = np.sort(v.owned_local)
        coords = PETSc.Vec().createMPI((len(sel), PETSc.DECIDE), bsize=3, comm=self.mesh.comm)
        coords.getArray()[:] = pos[sel]
        modes = PETSc.NullSpace().createRigidBody(coords)
        coords.destroy()
        return modes

    def _solver(self) -> PETSc.KSP:
        if self._ksp is not None:
            return self._ksp
        comm = self.mesh.comm
        if self.solver == "lu":
            self._ksp = direct_solver(self.mat, self.prefix, comm, refine=True)
            return self._ksp
        ksp = PETSc.KSP().create(comm=comm)
        ksp.setOptionsPrefix(self.prefix)
        ksp.setOperators(self.mat, self.pmat)
        is_v, is_p = self.layout.field_is("v"), self.layout.field_is("p")
        is_v.setBlockSize(3)
        self._modes = self._rigid_body_modes()
        is_v.compose("nearnullspace", self._modes)
        pc = ksp.getPC()
        pc.setType("fieldsplit")
        pc.setFieldSplitIS(("v", is_v), ("p", is_p))
        self.mat.setNullSpace(self._constant_pressure())
        # the split's inner solvers read their options when the PC is set up: keep the
        # presets in the database until then (the matrix holds its final values here)
        with OptionsManager(self.prefix, FIELDSPLIT_OPTIONS).inserted():
            ksp.setFromOptions()
            ksp.setUp()
        self._ksp = ksp
        return ksp

    def _constant_pressure(self) -> PETSc.NullSpace:
        lay = self.layout
        vec = lay.create_vec()
        local = np.zeros(lay.local_size)
        local[lay.fields["p"].all_local] = 1.0
        lay.local_to_global_insert(local, vec)
        vec.normalize()
        space = PETSc.NullSpace().create(vectors=[vec], comm=self.mesh.comm)
        vec.destroy()
        return space

    def solve(self, body_force=None, boundary_velocity=None, pressure_point=None,
              pressure_value: float = 0.0) -> Stokes3DResult:
        """Solve with a body force ``f(x) -> (..., 3)`` and wall velocity ``g(x) -> (..., 3)``.

        Collective.  ``pressure_point`` (LU path): the pressure DOF nearest to it is
        fixed to ``pressure_value`` (default: the first corner of the bounding box).
        The fieldsplit path returns the zero-mean pressure.  One solve per object: the
        wall constraints are applied to the matrix in place (its wall columns are then
        gone, and with them the lift of new wall values); a second call raises
        ``RuntimeError``.
        """
        if self._solved:
            raise RuntimeError("Stokes3D.solve: this system is already constrained; build a "
                               "new Stokes3D for other forces or wall velocities")
        self._solved = True
        lay, ci = self.layout, self.integrator
        v = lay.fields["v"]
        xq, _, _ = ci.geometry()
        parts = []
        if body_force is not None:
            parts.append((v.cell_local, ci.source("v", body_force(xq))))
        rhs = fa.assemble_vector(lay, parts)
        values = np.zeros(lay.local_size)
        if boundary_velocity is not None:
            ci.interpolate("v", boundary_velocity, values)
        fixed = lay.boundary_dofs("v", self.wall_tags)
        if self.solver == "lu":
            point = self._default_point() if pressure_point is None else pressure_point
            pin = fa.nearest_dof(ci, "p", point)
            values[pin] = pressure_value
            fixed = np.concatenate([fixed, pin]).astype(np.int32)
        fa.apply_dirichlet(lay, self.mat, rhs, fixed, values)
        if self.pmat is not None:
            scratch = rhs.duplicate()
            fa.apply_dirichlet(lay, self.pmat, scratch, fixed, values)
            scratch.destroy()
        ksp = self._solver()
        if self.solver == "fieldsplit":
            self.mat.getNullSpace().remove(rhs)
        x = lay.create_vec()
        t0 = time.perf_counter()
        solve(ksp, rhs, x, detail="3-D Stokes")
        elapsed = time.perf_counter() - t0
        local = lay.global_to_local(x)
        x.destroy()
        rhs.destroy()
        return Stokes3DResult(local, ksp.getIterationNumber(), elapsed, self.setup_s)

    def _default_point(self) -> np.ndarray:
        """Return the lowest corner of the mesh's bounding box (collective)."""
        xyz = self.mesh.vertex_xyz
        local = xyz.min(axis=0) if len(xyz) else np.full(3, np.inf)
        out = np.empty(3)
        self.mesh.comm.tompi4py().Allreduce(local, out, op=MPI.MIN)
        return out

    def destroy(self) -> None:
        """Free the matrices and the solver (collective)."""
        for obj in (self._ksp, self.mat, self.pmat):
            if obj is not None:
                obj.destroy()

