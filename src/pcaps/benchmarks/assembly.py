"""Assembly benchmark, pcaps side: element kernels + COO insertion into PETSc AIJ.

Operators (coefficient 10 inside the disk, 1 outside, on every form):

* ``P{k} mass+laplace``: ``c (u v + grad u . grad v)``, k = 1, 2, 3;
* ``P3 vector symgrad+mass``: ``c (2 eps(u) : eps(v) + u . v)``;
* ``Stokes P3/P2`` and ``Stokes P2/P1``: ``2 mu eps(u) : eps(v) - p div v - q div u``.

Each operator is timed on the same gmsh files as the peers (bench/peers), after one
warm-up, best of ``repeat``; the one-time COO preallocation is reported apart.  The
geometry is the isoparametric one of :class:`pcaps.mesh.plex.Mesh` of degree
``geometry`` (3: curved cells on the interface, the production setting; 1: straight
cells, the geometry the peers see).  The quadrature rule is pcaps' collapsed
Gauss-Jacobi rule exact to degree ``2 k_max`` for every geometry.
"""

from __future__ import annotations

import time
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

from pcaps.benchmarks.common import (
    COEF_IN,
    COEF_OUT,
    best_of,
    machine_info,
    mesh_folder,
    traffic_bytes,
    write_disk_msh,
)
from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.plex import Mesh
from pcaps.verify.fem import CENTER, RADIUS

#: name -> (fields, [(row, column, form)]); forms on the same block are summed.
OPERATORS = {
    "P1 mass+laplace": ([FieldSpec("u", 1)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P2 mass+laplace": ([FieldSpec("u", 2)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P3 mass+laplace": ([FieldSpec("u", 3)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P3 vector symgrad+mass": ([FieldSpec("u", 3, 2)],
                               [("u", "u", fa.SYMGRAD), ("u", "u", fa.MASS)]),
    "Stokes P3/P2": ([FieldSpec("u", 3, 2), FieldSpec("p", 2)],
                     [("u", "u", fa.SYMGRAD), ("u", "p", fa.GRAD), ("p", "u", fa.DIV)]),
    "Stokes P2/P1": ([FieldSpec("u", 2, 2), FieldSpec("p", 1)],
                     [("u", "u", fa.SYMGRAD), ("u", "p", fa.GRAD), ("p", "u", fa.DIV)]),
}

#: Mesh sizes: the largest gives ~1.05e6 DOFs for the P3 vector operator.
SIZES = (0.018, 0.009, 0.0045)
QUICK_SIZES = (0.1,)


class OperatorAssembly:
    """The pcaps assembly of one operator on one mesh, split into its stages (collective).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh.
    specs : list of FieldSpec
        The fields.
    forms : list of (str, str, int)
        (row field, column field, form); forms on the same block are summed.
    """

    def __init__(self, mesh: Mesh, specs: list[FieldSpec], forms: list[tuple[str, str, int]]):
        self.mesh = mesh
        self.comm = mesh.comm.tompi4py()
        self.layout = Layout(mesh, specs)
        self.qdeg = 2 * max(s.degree for s in specs)
        self.integrator = fa.CellIntegrator(self.layout, self.qdeg)
        self.coef = fa.region_coefficient(mesh, {labels.INNER: COEF_IN,
                                                 labels.OUTER: COEF_OUT,
                                                 labels.WALL_STRIP: COEF_OUT})
        self.forms = forms
        self.pairs: list[tuple[str, str]] = []
        for r, c, _ in forms:
            if (r, c) not in self.pairs:
                self.pairs.append((r, c))
        lay = self.layout
        self.blocks = [(lay.fields[r].cell_global, lay.fields[c].cell_global)
                       for r, c in self.pairs]
        self.element_entries = sum(rm.shape[1] * cm.shape[1] for rm, cm in self.blocks)
        self.coo: fa.CooMatrix | None = None

    def preallocate(self) -> fa.CooMatrix:
        """Create the matrix and its COO pattern (collective)."""
        self.coo = fa.CooMatrix(self.layout, self.blocks)
        return self.coo

    def kernels(self) -> list:
        """Element matrices of every block, the forms of a block summed in one pass (local)."""
        return [self.integrator.matrix([(form, self.coef) for rr, cc, form in self.forms
                                        if (rr, cc) == (r, c)], r, c)
                for r, c in self.pairs]

    def insert(self, vals: list) -> PETSc.Mat:
        """``MatSetValuesCOO`` + assembly of precomputed element matrices (collective)."""
        assert self.coo is not None, "prealloc() first"
        return self.coo.assemble(vals)

    def assemble(self) -> PETSc.Mat:
        """Kernels and insertion: one full assembly (collective)."""
        return self.insert(self.kernels())


def bench_operator(mesh: Mesh, specs, forms, repeat: int = 5) -> dict:
    """Time one operator on one mesh (collective): full cycle, kernels, insertion."""
    op = OperatorAssembly(mesh, specs, forms)
    comm = op.comm
    comm.Barrier()
    t0 = time.perf_counter()
    op.preallocate()
    comm.Barrier()
    t_prealloc = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    t_total, _ = best_of(op.assemble, repeat, comm)
    t_kernel, _ = best_of(op.kernels, repeat, comm)
    vals = op.kernels()
    t_insert, _ = best_of(lambda: op.insert(vals), repeat, comm)
    # did every rank get a core of its own?  CPU time over wall time of one kernel pass
    # (the element kernels are serial, compute-bound code): ~1 with a free core, ~0.5
    # when the rank shares it (an oversubscribed or loaded machine)
    comm.Barrier()
    w0, c0 = time.perf_counter(), time.process_time()
    op.kernels()
    frac = (time.process_time() - c0) / max(time.perf_counter() - w0, 1e-12)
    cpu_fraction = comm.allreduce(frac, op=MPI.MIN)
    ncells = mesh.global_num_cells()
    assert op.coo is not None
    nnz = int(comm.allreduce(op.coo.mat.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]))
    dofs = op.layout.global_size
    geom_nodes = (mesh.order + 1) * (mesh.order + 2) // 2
    nbytes = traffic_bytes(ncells, op.element_entries, geom_nodes, nnz)
    return {"cells": ncells, "dofs": dofs, "nonzeros": nnz,
            "element_entries": op.element_entries, "geometry_degree": mesh.order,
            "geometry_nodes": geom_nodes, "quadrature_degree": op.qdeg,
            "quadrature_points": op.integrator.nq,
            "assembly_s": t_total, "kernel_s": t_kernel, "insert_s": t_insert,
            "prealloc_s": t_prealloc, "kernel_cpu_fraction": cpu_fraction,
            "cells_per_s": ncells / t_total,
            "dofs_per_s": dofs / t_total, "nonzeros_per_s": nnz / t_total,
            "traffic_bytes": nbytes, "bytes_per_s": nbytes / t_total}


def run(comm=None, sizes=SIZES, repeat: int = 5, mesh_dir: str | Path | None = None,
        geometry_degrees=(3, 1), operators=None) -> dict:
    """Run the pcaps assembly benchmark (collective).

    Parameters
    ----------
    comm : petsc4py.PETSc.Comm, optional
        Communicator (default ``PETSc.COMM_WORLD``).
    sizes : sequence of float
        Mesh sizes ``h``.
    repeat : int
        Timed repetitions (after one warm-up); the best counts.
    mesh_dir : str or Path, optional
        Folder of the gmsh files (written there if missing; default: a temporary one).
    geometry_degrees : sequence of int
        Geometry degrees to run (3 curved, 1 straight).
    operators : sequence of str, optional
        Subset of :data:`OPERATORS` (default all).

    Returns
    -------
    dict
        ``{"study": "assembly", "machine": {...}, "cases": [...]}``.
    """
    comm = PETSc.COMM_WORLD if comm is None else comm
    mcomm = comm.tompi4py()
    folder = mesh_folder(mcomm, mesh_dir)
    names = list(OPERATORS) if operators is None else list(operators)
    curve = EllipseCurve(CENTER, RADIUS, RADIUS)
    cases = []
    for h in sizes:
        path = write_disk_msh(h, folder, comm=mcomm)
        for g in geometry_degrees:
            mesh = Mesh.from_file(path, comm=comm, order=g, curve=curve)
            for name in names:
                specs, forms = OPERATORS[name]
                try:
                    r = bench_operator(mesh, specs, forms, repeat)
                    passed, error = True, None
                except Exception as exc:  # a failed case is reported, not fatal
                    r, passed, error = {}, False, f"{type(exc).__name__}: {exc}"
                case = {"name": f"pcaps {name} h={h:g} geometry=P{g}", "code": "pcaps",
                        "operator": name, "h": h, "mesh": path.name, "passed": passed,
                        "ranks": mcomm.size, **r}
                if error:
                    case["error"] = error
                cases.append(case)
    return {"study": "assembly", "machine": machine_info(mcomm), "cases": cases}


def profile(name: str, h: float, mesh_dir: str | Path, geometry: int = 3, calls: int = 3,
            top: int = 12) -> list[dict]:
    """Profile (cProfile) ``calls`` full assemblies of one operator, serial (``COMM_SELF``).

    Returns the ``top`` functions by own time: ``function``, ``ncalls``, ``tottime_s``
    and ``cumtime_s`` per assembly.
    """
    import cProfile
    import pstats

    from mpi4py import MPI as _MPI

    path = write_disk_msh(h, mesh_dir, comm=_MPI.COMM_SELF)
    mesh = Mesh.from_file(path, comm=PETSc.COMM_SELF, order=geometry,
                          curve=EllipseCurve(CENTER, RADIUS, RADIUS))
    specs, forms = OPERATORS[name]
    op = OperatorAssembly(mesh, specs, forms)
    op.preallocate()
    op.assemble()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(calls):
        op.assemble()
    prof.disable()
    stats = pstats.Stats(prof)
    rows = []
    table = stats.stats  # type: ignore[attr-defined]  # pstats keeps its table here
    for (fname, line, func), (_cc, nc, tt, ct, _callers) in table.items():
        rows.append({"function": f"{Path(fname).name}:{line}({func})", "ncalls": nc // calls,
                     "tottime_s": tt / calls, "cumtime_s": ct / calls})
    rows.sort(key=lambda r: -r["tottime_s"])
    return rows[:top]
