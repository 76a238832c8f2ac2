"""Solver benchmark, pcaps side: direct solvers and Stokes field splits against DOFs.

The system is Stokes P3/P2 (or P2/P1) with a viscosity jumping from 10 inside the disk to
1 outside, on the benchmark's gmsh meshes with the curved P3 geometry: ``u = 0`` on the
walls, the pressure fixed at the corner (0, 0) (the point constraint of (3.11)), a smooth
body force.  The zero pressure-pressure block is stored (the pattern of a saddle point
that direct solvers see).

* Direct solvers (``preonly`` + LU): MUMPS, SuperLU_dist and UMFPACK (serial only), each
  where ``PETSc.Sys.hasExternalPackage`` reports it (SuperLU_dist with
  ``replacetinypivot``: its static pivoting meets the zero pressure block, and without it
  the solution is NaN): factorization (``KSPSetUp``:
  symbolic + numeric) and solve times, the relative residual, the resident memory the
  factor holds (RSS after minus before the factorization, and the growth of the peak RSS;
  per rank, maximum over ranks) and, for MUMPS, INFOG(16)/(17) (estimated MB, max/sum
  over ranks), INFOG(21)/(22) (effective MB, max/sum) and INFOG(29) (entries in factors).
* Field splits (FGMRES, rtol 1e-8): ``PCFIELDSPLIT`` Schur, factorization ``upper`` or
  ``full``, Schur preconditioner ``a11`` taken from a preconditioning matrix whose
  pressure block is ``-(1/mu) M_p`` (the pressure mass with coefficient 1/mu per phase;
  negative like the Schur complement), applied exactly (LU); the velocity block by LU
  (MUMPS) or by an inner CG solve (rtol 1e-4) preconditioned by BoomerAMG or GAMG.
  Splits are named: ``layout.field_is("u")``/``("p")``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.benchmarks.common import (
    COEF_IN,
    COEF_OUT,
    machine_info,
    max_rss_bytes,
    mesh_folder,
    rss_bytes,
    write_disk_msh,
)
from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.plex import Mesh
from pcaps.verify.fem import CENTER, RADIUS

SIZES = (0.08, 0.04, 0.02)
QUICK_SIZES = (0.2,)

#: direct solver name -> (PETSc external package, serial only)
DIRECT = {"mumps": ("mumps", False), "superlu_dist": ("superlu_dist", False),
          "umfpack": ("suitesparse", True)}

#: field-split variant -> (Schur factorization, options of the velocity block)
FIELDSPLIT = {
    "schur-upper/u-lu": ("upper", {"ksp_type": "preonly", "pc_type": "lu",
                                   "pc_factor_mat_solver_type": "mumps"}),
    "schur-full/u-lu": ("full", {"ksp_type": "preonly", "pc_type": "lu",
                                 "pc_factor_mat_solver_type": "mumps"}),
    "schur-upper/u-cg-hypre": ("upper", {"ksp_type": "cg", "ksp_rtol": 1e-4,
                                         "ksp_max_it": 200, "pc_type": "hypre",
                                         "pc_hypre_type": "boomeramg"}),
    "schur-upper/u-cg-gamg": ("upper", {"ksp_type": "cg", "ksp_rtol": 1e-4,
                                        "ksp_max_it": 200, "pc_type": "gamg"}),
}

MUMPS_INFOG = {16: "est_max_MB", 17: "est_sum_MB", 21: "eff_max_MB", 22: "eff_sum_MB",
               29: "factor_entries"}


class StokesSystem:
    """Assembled Stokes saddle point, its preconditioning matrix and right-hand side.

    Collective.  ``A`` carries a zero pressure block, ``P`` the block ``-(1/mu) M_p``;
    the Dirichlet rows/columns are eliminated symmetrically in both.

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh.
    ku, kp : int
        Velocity and pressure degrees.
    """

    def __init__(self, mesh: Mesh, ku: int = 3, kp: int = 2):
        lay = Layout(mesh, [FieldSpec("u", ku, 2), FieldSpec("p", kp)])
        self.layout = lay
        u, p = lay.fields["u"], lay.fields["p"]
        ci = fa.CellIntegrator(lay, 2 * ku)
        mu = fa.region_coefficient(mesh, {labels.INNER: COEF_IN, labels.OUTER: COEF_OUT,
                                          labels.WALL_STRIP: COEF_OUT})
        blocks = [(u.cell_global, u.cell_global), (u.cell_global, p.cell_global),
                  (p.cell_global, u.cell_global), (p.cell_global, p.cell_global)]
        common = [ci.matrix(fa.SYMGRAD, "u", "u", mu), ci.matrix(fa.GRAD, "u", "p"),
                  ci.matrix(fa.DIV, "p", "u")]
        self.A = fa.CooMatrix(lay, blocks).assemble(common + [ci.matrix(fa.MASS, "p", "p",
                                                                        0.0)])
        self.P = fa.CooMatrix(lay, blocks).assemble(common + [ci.matrix(fa.MASS, "p", "p",
                                                                        -1.0 / mu)])
        xq, _, _ = ci.geometry()
        f = np.stack([np.sin(2 * np.pi * xq[..., 1]), np.cos(2 * np.pi * xq[..., 0])], -1)
        self.rhs = fa.assemble_vector(lay, [(u.cell_local, ci.source("u", f))])
        dofs = np.concatenate([lay.boundary_dofs("u", labels.WALLS),
                               fa.nearest_dof(ci, "p", (0.0, 0.0))])
        zero = np.zeros(lay.local_size)
        fa.apply_dirichlet(lay, self.A, self.rhs, dofs, zero)
        scratch = lay.create_vec()
        fa.apply_dirichlet(lay, self.P, scratch, dofs, zero)
        scratch.destroy()
        self.dofs = lay.global_size
        self.cells = mesh.global_num_cells()

    def residual(self, x: PETSc.Vec) -> float:
        """Relative residual ``|A x - b| / |b|`` (collective)."""
        r = self.rhs.duplicate()
        self.A.mult(x, r)
        r.axpy(-1.0, self.rhs)
        return r.norm() / self.rhs.norm()


def _tmax(comm, t: float) -> float:
    return comm.allreduce(t, op=MPI.MAX)


def _cpu_fraction(comm, wall0: float, cpu0: float) -> float:
    """Process CPU time over wall time since (wall0, cpu0), minimum over ranks.

    About 1 when each rank had a core to itself; well below 1 on a loaded machine (then
    the timings and speedups measure the load, not the solver).
    """
    frac = (time.process_time() - cpu0) / max(time.perf_counter() - wall0, 1e-12)
    return comm.allreduce(frac, op=MPI.MIN)


def _set_options(prefix: str, opts: dict) -> None:
    o = PETSc.Options()
    for k, v in opts.items():
        o[prefix + k] = v


def direct_case(system: StokesSystem, solver: str) -> dict:
    """Factor and solve with one direct solver (collective)."""
    comm = system.layout.mesh.comm
    mcomm = comm.tompi4py()
    ksp = PETSc.KSP().create(comm=comm)
    prefix = f"bench_{solver}_"
    if solver == "superlu_dist":
        _set_options(prefix, {"mat_superlu_dist_replacetinypivot": "1"})
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(system.A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType(solver)
    ksp.setFromOptions()
    x = system.A.createVecRight()
    rss0, peak0 = rss_bytes(), max_rss_bytes()
    mcomm.Barrier()
    t0, c0 = time.perf_counter(), time.process_time()
    ksp.setUp()
    t_factor = _tmax(mcomm, time.perf_counter() - t0)
    rss1, peak1 = rss_bytes(), max_rss_bytes()
    t0 = time.perf_counter()
    ksp.solve(system.rhs, x)
    t_solve = _tmax(mcomm, time.perf_counter() - t0)
    out = {"factor_s": t_factor, "solve_s": t_solve, "residual": system.residual(x),
           "cpu_fraction": _cpu_fraction(mcomm, t0, c0),
           "rss_delta_MB": mcomm.allreduce(rss1 - rss0, op=MPI.MAX) / 2**20,
           "maxrss_delta_MB": mcomm.allreduce(peak1 - peak0, op=MPI.MAX) / 2**20}
    if solver == "mumps":
        fmat = pc.getFactorMatrix()
        out["mumps_infog"] = {name: int(fmat.getMumpsInfog(i))
                              for i, name in MUMPS_INFOG.items()}
    ksp.destroy()
    x.destroy()
    return out


def fieldsplit_case(system: StokesSystem, variant: str) -> dict:
    """Solve with one Schur field-split variant (collective)."""
    fact, uopts = FIELDSPLIT[variant]
    comm = system.layout.mesh.comm
    mcomm = comm.tompi4py()
    prefix = "bench_fs_" + variant.replace("/", "_").replace("-", "_") + "_"
    _set_options(prefix + "fieldsplit_u_", uopts)
    _set_options(prefix + "fieldsplit_p_", {"ksp_type": "preonly", "pc_type": "lu"})
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(system.A, system.P)
    ksp.setType("fgmres")
    ksp.setTolerances(rtol=1e-8, max_it=300)
    ksp.setGMRESRestart(300)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    isu = system.layout.field_is("u")
    isu.setBlockSize(2)
    isp = system.layout.field_is("p")
    pc.setFieldSplitIS(("u", isu), ("p", isp))
    pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
    facts = {"upper": PETSc.PC.SchurFactType.UPPER,
             "full": PETSc.PC.SchurFactType.FULL}
    pc.setFieldSplitSchurFactType(facts[fact])
    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.A11)
    ksp.setFromOptions()
    x = system.A.createVecRight()
    mcomm.Barrier()
    t00, c0 = time.perf_counter(), time.process_time()
    t0 = t00
    ksp.setUp()
    t_setup = _tmax(mcomm, time.perf_counter() - t0)
    t0 = time.perf_counter()
    ksp.solve(system.rhs, x)
    t_solve = _tmax(mcomm, time.perf_counter() - t0)
    subksp = pc.getFieldSplitSubKSP()
    inner = subksp[0]
    out = {"setup_s": t_setup, "solve_s": t_solve, "total_s": t_setup + t_solve,
           "iterations": ksp.getIterationNumber(),
           "converged": bool(ksp.getConvergedReason() > 0),
           "velocity_ksp_last_iterations": inner.getIterationNumber(),
           "cpu_fraction": _cpu_fraction(mcomm, t00, c0),
           "residual": system.residual(x)}
    ksp.destroy()
    x.destroy()
    isu.destroy()
    isp.destroy()
    return out


def _available(package: str, serial_only: bool, size: int) -> str | None:
    if not PETSc.Sys.hasExternalPackage(package):
        return f"PETSc built without {package}"
    if serial_only and size > 1:
        return "serial only"
    return None


def run(comm=None, sizes=SIZES, mesh_dir: str | Path | None = None, ku: int = 3,
        kp: int = 2, direct=None, fieldsplit=None) -> dict:
    """Run the solver benchmark (collective).

    Parameters
    ----------
    comm : petsc4py.PETSc.Comm, optional
        Communicator (default ``PETSc.COMM_WORLD``).
    sizes : sequence of float
        Mesh sizes ``h`` (the refinements).
    mesh_dir : str or Path, optional
        Folder of the gmsh files (written there if missing; default: a temporary one).
    ku, kp : int
        Velocity and pressure degrees.
    direct, fieldsplit : sequence of str, optional
        Subsets of :data:`DIRECT` and :data:`FIELDSPLIT` (default all).

    Returns
    -------
    dict
        ``{"study": "solvers", "machine": {...}, "cases": [...]}``.
    """
    comm = PETSc.COMM_WORLD if comm is None else comm
    mcomm = comm.tompi4py()
    folder = mesh_folder(mcomm, mesh_dir)
    curve = EllipseCurve(CENTER, RADIUS, RADIUS)
    direct = list(DIRECT) if direct is None else list(direct)
    fieldsplit = list(FIELDSPLIT) if fieldsplit is None else list(fieldsplit)
    system_name = f"Stokes P{ku}/P{kp}"
    cases = []
    for h in sizes:
        path = write_disk_msh(h, folder, comm=mcomm)
        mesh = Mesh.from_file(path, comm=comm, order=3, curve=curve)
        system = StokesSystem(mesh, ku, kp)
        base = {"system": system_name, "h": h, "mesh": path.name, "cells": system.cells,
                "dofs": system.dofs, "ranks": mcomm.size}
        runs = [("direct", s, direct_case) for s in direct] + \
            [("fieldsplit", v, fieldsplit_case) for v in fieldsplit]
        for kind, name, func in runs:
            case = {"name": f"{kind} {name} {system_name} h={h:g}", "kind": kind,
                    "solver": name, **base}
            skip = _available(*DIRECT[name], mcomm.size) if kind == "direct" else None
            if skip:
                case.update(passed=True, skipped=skip)
            else:
                try:
                    case.update(passed=True, **func(system, name))
                except Exception as exc:  # a failed case is reported, not fatal
                    case.update(passed=False, error=f"{type(exc).__name__}: {exc}")
            cases.append(case)
        system.A.destroy()
        system.P.destroy()
    return {"study": "solvers", "machine": machine_info(mcomm), "cases": cases}
