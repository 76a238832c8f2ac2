"""Solver benchmark, pcaps side: the production Stokes solvers against DOFs.

The system is the production :class:`~pcaps.physics.stokes.StokesProblem` -- Stokes
P3/P2 (or P2/P1) with a continuous pressure here, a viscosity jumping from 10 inside the
disk to 1 outside, on the benchmark's gmsh meshes with the curved P3 geometry:
``v = 0`` on the walls, the pressure fixed at the corner (0, 0) (the point constraint of
(3.11)) for LU, its constant null space for the Krylov presets, a smooth body force.

* Direct solvers (the ``"lu"`` preset with ``-<prefix>pc_factor_mat_solver_type``):
  MUMPS, SuperLU_dist and UMFPACK (serial only), each where
  ``PETSc.Sys.hasExternalPackage`` reports it (SuperLU_dist with ``replacetinypivot``:
  its static pivoting meets the zero pressure block, and without it the solution is
  NaN): factorization (``KSPSetUp``: symbolic + numeric) and solve times, the relative
  residual, the resident memory the factor holds (RSS after minus before the
  factorization, and the growth of the peak RSS; per rank, maximum over ranks) and, for
  MUMPS, INFOG(16)/(17) (estimated MB, max/sum over ranks), INFOG(21)/(22) (effective
  MB, max/sum) and INFOG(29) (entries in factors).
* Field splits: the presets of :data:`pcaps.solvers.STOKES_PRESETS` built by
  :func:`pcaps.solvers.stokes_solver` (the one place), with the option deltas of
  :data:`FIELDSPLIT` for the variants (a full Schur factorization, GAMG instead of
  BoomerAMG, a looser inner tolerance).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.benchmarks.common import (
    COEF_IN,
    COEF_OUT,
    machine_info,
    max_rss_bytes,
    mesh_folder,
    rss_bytes,
    write_disk_msh,
)
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.plex import Mesh
from pcaps.physics.stokes import StokesProblem
from pcaps.solvers import OptionsManager
from pcaps.verify.fem import CENTER, RADIUS

SIZES = (0.08, 0.04, 0.02)
QUICK_SIZES = (0.2,)

#: direct solver name -> (PETSc external package, serial only)
DIRECT = {"mumps": ("mumps", False), "superlu_dist": ("superlu_dist", False),
          "umfpack": ("suitesparse", True)}

#: field-split variant -> (production preset, option deltas under its prefix)
FIELDSPLIT = {
    "schur": ("schur", {}),
    "schur-full": ("schur", {"pc_fieldsplit_schur_fact_type": "full"}),
    "schur-krylov": ("schur-krylov", {}),
    "schur-krylov/v-rtol-1e-4": ("schur-krylov", {"fieldsplit_v_ksp_rtol": "1e-4"}),
    "schur-krylov/v-gamg": ("schur-krylov", {"fieldsplit_v_pc_type": "gamg"}),
}

MUMPS_INFOG = {16: "est_max_MB", 17: "est_sum_MB", 21: "eff_max_MB", 22: "eff_sum_MB",
               29: "factor_entries"}


def body_force(x: np.ndarray) -> np.ndarray:
    """Return the smooth body force ``(sin 2 pi y, cos 2 pi x)`` of the benchmark."""
    return np.stack([np.sin(2 * np.pi * x[..., 1]), np.cos(2 * np.pi * x[..., 0])], -1)


def stokes_system(mesh: Mesh, ku: int, preset: str, prefix: str) -> StokesProblem:
    """Return the benchmark's production Stokes problem (collective)."""
    return StokesProblem(mesh, 1.0, COEF_OUT, COEF_IN, interface="free", degree=ku,
                         discontinuous_pressure=False, solver=preset, prefix=prefix)


def _rhs(st: StokesProblem):
    values = st.boundary_values()
    return st.constrain(st.forcing(body_force=body_force), values), values


def _residual(st: StokesProblem, x, rhs) -> float:
    r = rhs.duplicate()
    st.matrix.mult(x, r)
    r.axpy(-1.0, rhs)
    out = r.norm() / rhs.norm()
    r.destroy()
    return out


def _tmax(comm, t: float) -> float:
    return comm.allreduce(t, op=MPI.MAX)


def _cpu_fraction(comm, wall0: float, cpu0: float) -> float:
    """Process CPU time over wall time since (wall0, cpu0), minimum over ranks.

    About 1 when each rank had a core to itself; well below 1 on a loaded machine (then
    the timings and speedups measure the load, not the solver).
    """
    frac = (time.process_time() - cpu0) / max(time.perf_counter() - wall0, 1e-12)
    return comm.allreduce(frac, op=MPI.MIN)


def direct_case(mesh: Mesh, ku: int, solver: str) -> dict:
    """Factor and solve with one direct solver of the ``"lu"`` preset (collective)."""
    mcomm = mesh.comm.tompi4py()
    prefix = f"bench_{solver}_"
    opts = {"pc_factor_mat_solver_type": solver}
    if solver == "superlu_dist":
        opts["mat_superlu_dist_replacetinypivot"] = "1"
    st = stokes_system(mesh, ku, "lu", prefix)
    with OptionsManager(prefix, opts).inserted():
        ksp = st.flow_solver()
        rss0, peak0 = rss_bytes(), max_rss_bytes()
        mcomm.Barrier()
        t0, c0 = time.perf_counter(), time.process_time()
        ksp.setUp()
        t_factor = _tmax(mcomm, time.perf_counter() - t0)
    rss1, peak1 = rss_bytes(), max_rss_bytes()
    rhs, _ = _rhs(st)
    x = rhs.duplicate()
    t0 = time.perf_counter()
    solvers.solve(ksp, rhs, x)
    t_solve = _tmax(mcomm, time.perf_counter() - t0)
    out = {"factor_s": t_factor, "solve_s": t_solve, "residual": _residual(st, x, rhs),
           "cpu_fraction": _cpu_fraction(mcomm, t0, c0),
           "rss_delta_MB": mcomm.allreduce(rss1 - rss0, op=MPI.MAX) / 2**20,
           "maxrss_delta_MB": mcomm.allreduce(peak1 - peak0, op=MPI.MAX) / 2**20,
           "dofs": st.layout.global_size}
    if solver == "mumps":
        fmat = ksp.getPC().getFactorMatrix()
        out["mumps_infog"] = {name: int(fmat.getMumpsInfog(i))
                              for i, name in MUMPS_INFOG.items()}
    solvers.destroy(rhs, x)
    st.destroy()
    return out


def fieldsplit_case(mesh: Mesh, ku: int, variant: str) -> dict:
    """Solve with one production field-split preset (and its option deltas) (collective)."""
    preset, opts = FIELDSPLIT[variant]
    mcomm = mesh.comm.tompi4py()
    prefix = "bench_fs_" + variant.replace("/", "_").replace("-", "_") + "_"
    st = stokes_system(mesh, ku, preset, prefix)
    mcomm.Barrier()
    t00, c0 = time.perf_counter(), time.process_time()
    with OptionsManager(prefix, opts).inserted():
        ksp = st.flow_solver()                  # built and set up
    t_setup = _tmax(mcomm, time.perf_counter() - t00)
    rhs, values = _rhs(st)
    t0 = time.perf_counter()
    x = st.solve_rhs(rhs, values_local=values)
    t_solve = _tmax(mcomm, time.perf_counter() - t0)
    inner = ksp.getPC().getFieldSplitSubKSP()[0]
    out = {"setup_s": t_setup, "solve_s": t_solve, "total_s": t_setup + t_solve,
           "iterations": ksp.getIterationNumber(),
           "converged": bool(ksp.getConvergedReason() > 0),
           "velocity_ksp_last_iterations": inner.getIterationNumber(),
           "cpu_fraction": _cpu_fraction(mcomm, t00, c0),
           "residual": _residual(st, x, rhs), "dofs": st.layout.global_size}
    solvers.destroy(rhs, x)
    st.destroy()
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
        Velocity and pressure degrees (``kp = ku - 1``).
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
        base = {"system": system_name, "h": h, "mesh": path.name,
                "cells": mesh.global_num_cells(), "ranks": mcomm.size}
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
                    case.update(passed=True, **func(mesh, ku, name))
                except Exception as exc:  # a failed case is reported, not fatal
                    case.update(passed=False, error=f"{type(exc).__name__}: {exc}")
            cases.append(case)
        mesh.destroy()
    return {"study": "solvers", "machine": machine_info(mcomm), "cases": cases}
