"""Assembly benchmark, DOLFINx 0.5.2 side (run by Debian's python3, not the pcaps venv).

Reads the benchmark's gmsh files (the ones pcaps reads) with gmsh + ``gmshio.model_to_mesh``
(0.5.2's ``read_from_msh`` returns an undefined name), sets a DG0 coefficient (``--coef-in``
on the cells of physical tag ``--inner-tag``, ``--coef-out`` elsewhere) and times
``A.zeroEntries(); assemble_matrix(A, a); A.assemble()`` into a preallocated PETSc matrix,
after one warm-up, best of ``--repeat``.  Form compilation (JIT) and the matrix creation
(sparsity pattern) are timed apart.  The quadrature is fixed to degree ``2 k_max`` with
the rule ``--rule`` (``Gauss-Jacobi``: collapsed Gauss-Jacobi, the rule pcaps uses; ``default``:
basix' Xiao-Gimbutas rule).  A ``-p3`` mesh file (gmsh order 3) gives the DOLFINx mesh a
cubic coordinate element.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import gmsh
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fpetsc
from dolfinx.io import gmshio
from mpi4py import MPI
from petsc4py import PETSc


def read_mesh(path: str, comm):
    """DOLFINx mesh and cell tags of a gmsh file (collective)."""
    if comm.rank == 0:
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.merge(path)
    mesh, ct, _ = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    if comm.rank == 0:
        gmsh.finalize()
    return mesh, ct


def form_of(name: str, mesh, c, qdeg: int, rule: str):
    """Bilinear form of one benchmark operator and its function space."""
    dx = ufl.Measure("dx", domain=mesh,
                     metadata={"quadrature_degree": qdeg, "quadrature_rule": rule})
    cell = mesh.ufl_cell()
    sym, grad, inner, div = ufl.sym, ufl.grad, ufl.inner, ufl.div
    if name.endswith("mass+laplace"):
        V = fem.FunctionSpace(mesh, ("Lagrange", int(name[1])))
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        a = c * (u * v + inner(grad(u), grad(v))) * dx
    elif name == "P3 vector symgrad+mass":
        V = fem.VectorFunctionSpace(mesh, ("Lagrange", 3))
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        a = c * (2 * inner(sym(grad(u)), sym(grad(v))) + inner(u, v)) * dx
    elif name.startswith("Stokes"):
        ku, kp = int(name[8]), int(name[11])
        el = ufl.MixedElement([ufl.VectorElement("Lagrange", cell, ku),
                               ufl.FiniteElement("Lagrange", cell, kp)])
        V = fem.FunctionSpace(mesh, el)
        u, p = ufl.TrialFunctions(V)
        v, q = ufl.TestFunctions(V)
        a = (2 * c * inner(sym(grad(u)), sym(grad(v))) - p * div(v) - q * div(u)) * dx
    else:
        raise ValueError(f"unknown operator {name!r}")
    return V, a


def best_of(func, repeat: int, comm) -> float:
    func()
    best = np.inf
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        func()
        best = min(best, comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    return best


def bench(path: str, names: list[str], repeat: int, rule: str, inner_tag: int,
          coef_in: float, coef_out: float, comm) -> list[dict]:
    mesh, ct = read_mesh(path, comm)
    Q = fem.FunctionSpace(mesh, ("DG", 0))
    c = fem.Function(Q)
    c.x.array[:] = coef_out
    cells = ct.indices[ct.values == inner_tag]
    c.x.array[Q.dofmap.list.array[cells]] = coef_in
    c.x.scatter_forward()
    ncells = mesh.topology.index_map(2).size_global
    gdeg = mesh.ufl_domain().ufl_coordinate_element().degree()
    out = []
    for name in names:
        kmax = max(int(ch) for ch in name.split()[-1].replace("/", "") if ch.isdigit()) \
            if name.startswith("Stokes") else int(name[1])
        qdeg = 2 * kmax
        V, a = form_of(name, mesh, c, qdeg, rule)
        t0 = time.perf_counter()
        a = fem.form(a)
        t_jit = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        comm.Barrier()
        t0 = time.perf_counter()
        A = fpetsc.create_matrix(a)
        t_prealloc = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)

        def assemble(A=A, a=a):
            A.zeroEntries()
            fpetsc.assemble_matrix(A, a)
            A.assemble()

        t = best_of(assemble, repeat, comm)
        nnz = int(comm.allreduce(A.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]))
        imap = V.dofmap.index_map
        dofs = imap.size_global * V.dofmap.index_map_bs
        ndof_cell = V.dofmap.dof_layout.num_dofs * V.dofmap.bs
        out.append({"operator": name, "cells": ncells, "dofs": dofs, "nonzeros": nnz,
                    "element_entries": ndof_cell * ndof_cell, "geometry_degree": gdeg,
                    "geometry_nodes": (gdeg + 1) * (gdeg + 2) // 2,
                    "quadrature_degree": qdeg, "quadrature_rule": rule,
                    "assembly_s": t, "prealloc_s": t_prealloc, "jit_s": t_jit,
                    "cells_per_s": ncells / t, "dofs_per_s": dofs / t,
                    "nonzeros_per_s": nnz / t})
        A.destroy()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("msh", nargs="+", help="gmsh files")
    p.add_argument("--operators", nargs="+", required=True)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--rule", default="Gauss-Jacobi")
    p.add_argument("--inner-tag", type=int, required=True)
    p.add_argument("--coef-in", type=float, default=10.0)
    p.add_argument("--coef-out", type=float, default=1.0)
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    cases = []
    for path in args.msh:
        for r in bench(path, args.operators, args.repeat, args.rule, args.inner_tag,
                       args.coef_in, args.coef_out, comm):
            r["mesh"] = path.rsplit("/", 1)[-1]
            r["ranks"] = comm.size
            cases.append(r)
    if comm.rank == 0:
        import dolfinx

        json.dump({"code": "dolfinx", "version": dolfinx.__version__, "cases": cases},
                  sys.stdout)
        sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
