"""Assembly benchmark, scikit-fem side (run by build/bench-venv's python).

Reads the benchmark's gmsh files with meshio and builds ``skfem.MeshTri(points, cells)``:
straight (P1) geometry, whatever the file's order.  The coefficient is piecewise
constant per cell (``--coef-in`` on physical tag ``--inner-tag``, ``--coef-out``
elsewhere), passed at the quadrature points.  The bases (geometry mapping and basis
values at every quadrature point, which scikit-fem precomputes) are built once and timed
apart (``setup_s``); ``assembly_s`` is ``asm`` of every block into scipy sparse and, for
Stokes, ``bmat`` into one CSR matrix, after one warm-up, best of ``--repeat`` (fewer,
reported as ``repeats``, where they would take more than ``--budget`` seconds).  The
quadrature is scikit-fem's rule of order ``2 k_max``.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import meshio
import numpy as np
import scipy.sparse as sp
import skfem
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP1,
    ElementTriP2,
    ElementTriP3,
    ElementVector,
    asm,
)
from skfem.helpers import ddot, div, dot, grad, sym_grad

ELEMENTS = {1: ElementTriP1, 2: ElementTriP2, 3: ElementTriP3}


@BilinearForm
def mass_laplace(u, v, w):
    return w.c * (u * v + dot(grad(u), grad(v)))


@BilinearForm
def symgrad_mass(u, v, w):
    return w.c * (2.0 * ddot(sym_grad(u), sym_grad(v)) + dot(u, v))


@BilinearForm
def viscous(u, v, w):
    return 2.0 * w.c * ddot(sym_grad(u), sym_grad(v))


@BilinearForm
def divergence(u, q, w):
    return -q * div(u)


def read_mesh(path: str, inner_tag: int, coef_in: float, coef_out: float):
    """Straight triangle mesh and per-cell coefficient of a gmsh file."""
    m = meshio.read(path)
    tri = [i for i, cb in enumerate(m.cells) if cb.type.startswith("triangle")]
    cells = np.concatenate([m.cells[i].data[:, :3] for i in tri])
    tags = np.concatenate([m.cell_data["gmsh:physical"][i] for i in tri])
    used = np.unique(cells)
    renum = np.full(len(m.points), -1, dtype=np.int64)
    renum[used] = np.arange(len(used))
    mesh = skfem.MeshTri(np.ascontiguousarray(m.points[used, :2].T),
                         np.ascontiguousarray(renum[cells].T))
    coef = np.where(tags == inner_tag, coef_in, coef_out)
    return mesh, coef


def best_of(func, repeat: int, budget: float) -> tuple[float, int]:
    """Best time of ``repeat`` calls after a warm-up, and the repeats done.

    Fewer repeats are done where they would exceed ``budget`` seconds (judged from the
    warm-up).
    """
    t0 = time.perf_counter()
    func()
    warm = time.perf_counter() - t0
    n = max(1, min(repeat, int(budget / max(warm, 1e-9))))
    best = np.inf
    for _ in range(n):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best, n


def setup(name: str, mesh, coef):
    """Bases and the assembly closure of one operator."""
    if name.endswith("mass+laplace"):
        k = int(name[1])
        bases = [Basis(mesh, ELEMENTS[k](), intorder=2 * k)]
    elif name == "P3 vector symgrad+mass":
        bases = [Basis(mesh, ElementVector(ElementTriP3()), intorder=6)]
    elif name.startswith("Stokes"):
        ku, kp = int(name[8]), int(name[11])
        bu = Basis(mesh, ElementVector(ELEMENTS[ku]()), intorder=2 * ku)
        bases = [bu, bu.with_element(ELEMENTS[kp]())]
    else:
        raise ValueError(f"unknown operator {name!r}")
    nq = bases[0].X.shape[1]
    cq = np.repeat(coef[:, None], nq, axis=1)
    if name.endswith("mass+laplace"):
        def assemble():
            return asm(mass_laplace, bases[0], c=cq)
    elif name.startswith("P3 vector"):
        def assemble():
            return asm(symgrad_mass, bases[0], c=cq)
    else:
        def assemble():
            a = asm(viscous, bases[0], c=cq)
            b = asm(divergence, bases[0], bases[1])
            return sp.bmat([[a, b.T], [b, None]], format="csr")
    return bases, nq, assemble


def bench(path: str, names: list[str], repeat: int, inner_tag: int, coef_in: float,
          coef_out: float, budget: float) -> list[dict]:
    mesh, coef = read_mesh(path, inner_tag, coef_in, coef_out)
    ncells = mesh.t.shape[1]
    out = []
    for name in names:
        t0 = time.perf_counter()
        bases, nq, assemble = setup(name, mesh, coef)
        t_setup = time.perf_counter() - t0
        t, nrep = best_of(assemble, repeat, budget)
        mat = assemble()
        dofs = int(sum(b.N for b in bases))
        qdeg = 2 * max(int(ch) for ch in name if ch.isdigit())
        entries = sum(b.Nbfun for b in bases) ** 2 if len(bases) == 1 else \
            bases[0].Nbfun ** 2 + 2 * bases[0].Nbfun * bases[1].Nbfun
        out.append({"operator": name, "cells": int(ncells), "dofs": dofs,
                    "nonzeros": int(mat.nnz), "element_entries": int(entries),
                    "geometry_degree": 1, "geometry_nodes": 3,
                    "quadrature_degree": qdeg,
                    "quadrature_points": int(nq), "assembly_s": t, "repeats": nrep,
                    "setup_s": t_setup,
                    "cells_per_s": ncells / t, "dofs_per_s": dofs / t,
                    "nonzeros_per_s": mat.nnz / t, "ranks": 1})
        del bases, mat
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("msh", nargs="+", help="gmsh files")
    p.add_argument("--operators", nargs="+", required=True)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--inner-tag", type=int, required=True)
    p.add_argument("--coef-in", type=float, default=10.0)
    p.add_argument("--coef-out", type=float, default=1.0)
    p.add_argument("--budget", type=float, default=60.0,
                   help="seconds of timed repeats per case at most (fewer repeats)")
    args = p.parse_args(argv)
    cases = []
    for path in args.msh:
        for r in bench(path, args.operators, args.repeat, args.inner_tag, args.coef_in,
                       args.coef_out, args.budget):
            r["mesh"] = path.rsplit("/", 1)[-1]
            cases.append(r)
    json.dump({"code": "scikit-fem", "version": skfem.__version__, "cases": cases},
              sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
