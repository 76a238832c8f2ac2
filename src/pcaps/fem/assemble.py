"""Assembly of matrices (COO into PETSc) and vectors from the Cython element kernels.

Python orchestrates here; every loop over cells or DOFs is in ``csrc/assembly.pyx`` or
a vectorised numpy expression.  A :class:`CellIntegrator` holds the tabulated elements
of one layout at one triangle quadrature rule; a :class:`CurveIntegrator` does the same
on the interface elements.  A :class:`CooMatrix` fixes the COO pattern of a list of
(row field, column field) blocks once, and is then refilled with ``MatSetValuesCOO``.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps._kernels import assembly as _k
from pcaps.fem.element import LagrangeLine, LagrangeTriangle
from pcaps.fem.quadrature import line_rule, triangle_rule
from pcaps.memory import trim_heap

MASS = _k.FORM_MASS
LAPLACE = _k.FORM_LAPLACE
SYMGRAD = _k.FORM_SYMGRAD
DIV = _k.FORM_DIV
GRAD = _k.FORM_GRAD
DIVDIV = _k.FORM_DIVDIV
CURVE_MASS = _k.CURVE_MASS
CURVE_STIFF = _k.CURVE_STIFF
CURVE_GRAD = _k.CURVE_GRAD


def region_coefficient(mesh, values: dict[int, float], default: float | None = None
                       ) -> np.ndarray:
    """Piecewise-constant coefficient per local cell from a {region tag: value} map."""
    out = np.full(mesh.num_cells, np.nan if default is None else default)
    for tag, val in values.items():
        out[mesh.cell_region == tag] = val
    if np.isnan(out).any():
        missing = sorted(set(np.unique(mesh.cell_region[np.isnan(out)]).tolist()))
        raise ValueError(f"region_coefficient: no value for region tags {missing}")
    return out


def _gradient_matrix(dphi: np.ndarray) -> np.ndarray:
    """Return reference gradients (nq, nn, 2) of a basis as one (nn, nq*2) matrix (BLAS)."""
    nn = dphi.shape[1]
    return np.ascontiguousarray(dphi.transpose(1, 0, 2).reshape(nn, -1))


def _reference_gradients(dmat: np.ndarray, u: np.ndarray, nq: int) -> np.ndarray:
    """``g[c, q, k, b] = sum_n dphi[q, n, b] u[c, n, k]``: nodal values (nc, nn, ncomp)."""
    nc, _, ncomp = u.shape
    g = np.matmul(u.transpose(0, 2, 1), dmat).reshape(nc, ncomp, nq, 2)
    return g.transpose(0, 2, 1, 3)


class CellIntegration(abc.ABC):
    """What the cell integrators of both dimensions share (local unless said).

    A subclass sets :attr:`element` (the Lagrange element class of its cells) and
    :attr:`rule` (its quadrature rule of a given degree) and computes ``geometry()``:
    :class:`CellIntegrator` on triangles, :class:`pcaps.fem.assemble3d.TetIntegrator`
    on tetrahedra.

    Parameters
    ----------
    layout : SectionLayout
        The layout whose fields are integrated.
    degree : int
        Polynomial degree the rule integrates exactly.
    """

    element: type
    rule: Any

    def __init__(self, layout, degree: int):
        self.layout = layout
        self.mesh = layout.mesh
        self.degree = int(degree)
        self.points, self.weights = type(self).rule(self.degree)
        self.nq = len(self.weights)
        geom = self.element(self.mesh.order)
        self.phig = geom.tabulate(self.points)
        self.dphig = np.ascontiguousarray(geom.tabulate_gradients(self.points))
        self._tab: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def tabulation(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Values (nq, nn) and reference gradients (nq, nn, dim) of the degree-k basis."""
        if k not in self._tab:
            el = self.element(k)
            self._tab[k] = (np.ascontiguousarray(el.tabulate(self.points)),
                            np.ascontiguousarray(el.tabulate_gradients(self.points)))
        return self._tab[k]

    @property
    def coords(self) -> np.ndarray:
        """Current geometry node positions per cell (ncells, ngeom, dim)."""
        return self.mesh.cell_coords

    @abc.abstractmethod
    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical points, ``|det J| w`` and inverse Jacobians at the quadrature points."""

    def _coef(self, coef) -> np.ndarray:
        coef = np.asarray(coef, dtype=float)
        nc = self.mesh.num_cells
        if coef.ndim == 0:
            coef = np.full(nc, float(coef))
        if coef.ndim == 1:
            coef = np.repeat(coef[:, None], self.nq, axis=1)
        return np.ascontiguousarray(coef)

    def integrate(self, values_q: np.ndarray) -> float:
        """Integral over all cells of a quantity at quadrature points (collective)."""
        _, wdet, _ = self.geometry()
        local = float(np.sum(wdet * values_q))
        return self.mesh.comm.tompi4py().allreduce(local)

    def node_coordinates(self, field: str) -> np.ndarray:
        """Physical positions of the field's nodes per cell, shape (nc, nn, dim)."""
        fld = self.layout.fields[field]
        geom = self.element(self.mesh.order)
        nodes = self.element(fld.degree).nodes
        return np.einsum("mn,cnd->cmd", geom.tabulate(nodes), self.coords)

    def interpolate(self, field: str, func, local: np.ndarray | None = None) -> np.ndarray:
        """Nodal interpolant of ``func(x) -> (..., ncomp)`` into a local array."""
        fld = self.layout.fields[field]
        if local is None:
            local = np.zeros(self.layout.local_size)
        xn = self.node_coordinates(field)
        val = np.asarray(func(xn), float).reshape(xn.shape[0], xn.shape[1], fld.ncomp)
        fld.set_cell_values(local, val)
        return local


class CellIntegrator(CellIntegration):
    """Tabulated elements of a layout at a triangle rule exact to ``degree`` (local).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        The layout whose fields are integrated.
    degree : int
        Polynomial degree the rule integrates exactly.
    """

    element = LagrangeTriangle
    rule = staticmethod(triangle_rule)

    def __init__(self, layout, degree: int):
        super().__init__(layout, degree)
        self._dphig_mat = _gradient_matrix(self.dphig)
        self._geometry: tuple | None = None
        self._geometry_of: np.ndarray | None = None

    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical points (nc, nq, 2), |det J| w (nc, nq), inverse Jacobians (nc, nq, 2, 2).

        Cached until the mesh moves (:meth:`pcaps.mesh.plex.Mesh.set_geometry` replaces
        ``cell_coords`` by a new array); the arrays returned are shared: do not modify.
        """
        x = self.coords
        if self._geometry is not None and self._geometry_of is x:
            return self._geometry
        xq = np.matmul(self.phig, x)
        jac = _reference_gradients(self._dphig_mat, x, self.nq)     # [c, q, d, e]
        det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
        inv = np.empty_like(jac)
        inv[..., 0, 0] = jac[..., 1, 1] / det
        inv[..., 0, 1] = -jac[..., 0, 1] / det
        inv[..., 1, 0] = -jac[..., 1, 0] / det
        inv[..., 1, 1] = jac[..., 0, 0] / det
        self._geometry = (xq, np.abs(det) * self.weights[None, :], inv)
        self._geometry_of = x
        return self._geometry

    def matrix(self, form, row: str, col: str, coef=1.0) -> np.ndarray:
        """Element matrices of a form (or a sum of forms) between two fields.

        Parameters
        ----------
        form : int or list of (int, coefficient)
            One of ``MASS, LAPLACE, SYMGRAD, DIV, GRAD, DIVDIV``, or a list of (form, coef)
            pairs summed in one pass over the cells.
        row, col : str
            Test and trial field names.
        coef : float or ndarray
            Coefficient when ``form`` is a single form: a scalar, a per-cell array, or an
            array at quadrature points (ncells, nq).

        Returns
        -------
        ndarray, shape (ncells, R*C)
        """
        terms = form if isinstance(form, (list, tuple)) else [(form, coef)]
        fr = self.layout.fields[row]
        fc = self.layout.fields[col]
        phr, dphr = self.tabulation(fr.degree)
        phc, dphc = self.tabulation(fc.degree)
        nc = self.mesh.num_cells
        out = np.empty((nc, phr.shape[1] * fr.ncomp * phc.shape[1] * fc.ncomp))
        affine = self.affine_cells()
        for n, (f, c) in enumerate(terms):
            _k.bilinear(f, self.coords, self.dphig, phr, dphr, fr.ncomp, phc, dphc, fc.ncomp,
                        self.weights, self._coef(c), affine, out, n > 0)
        return out

    def affine_cells(self) -> np.ndarray:
        """Return flags (uint8) of cells whose current geometry is affine."""
        return self.mesh.affine_cells()

    def source(self, field: str, f_q: np.ndarray) -> np.ndarray:
        """Element vectors of ``int f . v``; ``f_q`` (nc, nq[, ncomp])."""
        fld = self.layout.fields[field]
        ph, _ = self.tabulation(fld.degree)
        f_q = np.ascontiguousarray(np.asarray(f_q, float).reshape(self.mesh.num_cells,
                                                                  self.nq, fld.ncomp))
        out = np.empty((self.mesh.num_cells, ph.shape[1] * fld.ncomp))
        _k.linear_source(self.coords, self.dphig, ph, self.weights, f_q, out)
        return out

    def flux(self, field: str, g_q: np.ndarray) -> np.ndarray:
        """Element vectors of ``int G : grad v``; ``g_q`` (nc, nq, ncomp, 2)."""
        fld = self.layout.fields[field]
        _, dph = self.tabulation(fld.degree)
        g_q = np.ascontiguousarray(np.asarray(g_q, float).reshape(self.mesh.num_cells,
                                                                  self.nq, fld.ncomp, 2))
        out = np.empty((self.mesh.num_cells, dph.shape[1] * fld.ncomp))
        _k.linear_flux(self.coords, self.dphig, dph, self.weights, g_q, out)
        return out

    def evaluate(self, field: str, local: np.ndarray, gradient: bool = False):
        """Values (nc, nq, ncomp) of a field at quadrature points, and gradients.

        Gradients have shape (nc, nq, ncomp, 2).
        """
        fld = self.layout.fields[field]
        ph, dph = self.tabulation(fld.degree)
        u = fld.cell_values(local)
        val = np.matmul(ph, u)                                   # (nc, nq, ncomp)
        if not gradient:
            return val
        _, _, inv = self.geometry()
        gref = _reference_gradients(_gradient_matrix(dph), u, self.nq)
        return val, np.matmul(gref, inv)



class CurveIntegrator:
    """Tabulated line elements on the interface elements this rank owns (local).

    Only owned interface edges are integrated, so a sum over ranks counts every edge once.

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        Layout of the fields used on the curve.
    degree : int
        Polynomial degree the Gauss rule integrates exactly.
    """

    def __init__(self, layout, degree: int):
        self.layout = layout
        self.mesh = layout.mesh
        self.degree = int(degree)
        self.points, self.weights = line_rule(degree)
        self.nq = len(self.weights)
        geom = LagrangeLine(self.mesh.order)
        self.phig = np.ascontiguousarray(geom.tabulate(self.points))
        self.dphig = np.ascontiguousarray(geom.tabulate_derivatives(self.points))
        self.owned = self.mesh.interface_edge_owned

    @property
    def coords(self) -> np.ndarray:
        """Geometry nodes (start, end, interior) of the owned interface elements."""
        g = self.mesh.geometry
        return np.ascontiguousarray(g.edge_values(self.mesh.coordinates_local)[self.owned])

    def tabulation(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Values and reference derivatives (nq, k+1) of the degree-k line basis."""
        el = LagrangeLine(k)
        return (np.ascontiguousarray(el.tabulate(self.points)),
                np.ascontiguousarray(el.tabulate_derivatives(self.points)))

    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (ne, nq, 2), arc-length weights (ne, nq), unit tangents (ne, nq, 2)."""
        x = self.coords
        xq = np.einsum("qn,end->eqd", self.phig, x)
        dx = np.einsum("qn,end->eqd", self.dphig, x)
        speed = np.linalg.norm(dx, axis=2)
        return xq, speed * self.weights[None, :], dx / speed[..., None]

    def _coef(self, coef) -> np.ndarray:
        coef = np.asarray(coef, dtype=float)
        ne = int(self.owned.sum())
        if coef.ndim == 0:
            coef = np.full(ne, float(coef))
        if coef.ndim == 1:
            coef = np.repeat(coef[:, None], self.nq, axis=1)
        return np.ascontiguousarray(coef)

    def dofmap(self, field: str) -> np.ndarray:
        """Global DOF indices per owned interface element."""
        return self.layout.fields[field].edge_global[self.owned]

    def local_dofmap(self, field: str) -> np.ndarray:
        """Local DOF indices per owned interface element."""
        return np.ascontiguousarray(self.layout.fields[field].edge_local[self.owned])

    def matrix(self, form: int, field: str, coef=1.0) -> np.ndarray:
        """Element matrices of a curve form on a field, shape (ne, (n*ncomp)**2)."""
        fld = self.layout.fields[field]
        ph, dph = self.tabulation(fld.degree)
        n = ph.shape[1] * fld.ncomp
        out = np.empty((int(self.owned.sum()), n * n))
        _k.curve_bilinear(form, self.coords, self.dphig, ph, dph, fld.ncomp, self.weights,
                          self._coef(coef), out)
        return out

    def source(self, field: str, f_q: np.ndarray) -> np.ndarray:
        """Element vectors of ``int_C f . v dl``; ``f_q`` (ne, nq[, ncomp])."""
        fld = self.layout.fields[field]
        ph, _ = self.tabulation(fld.degree)
        ne = int(self.owned.sum())
        f_q = np.ascontiguousarray(np.asarray(f_q, float).reshape(ne, self.nq, fld.ncomp))
        out = np.empty((ne, ph.shape[1] * fld.ncomp))
        _k.curve_source(self.coords, self.dphig, ph, self.weights, f_q, out)
        return out

    def flux(self, field: str, g_q: np.ndarray) -> np.ndarray:
        """Element vectors of ``int_C g . d_l v dl``; ``g_q`` (ne, nq[, ncomp])."""
        fld = self.layout.fields[field]
        _, dph = self.tabulation(fld.degree)
        ne = int(self.owned.sum())
        g_q = np.ascontiguousarray(np.asarray(g_q, float).reshape(ne, self.nq, fld.ncomp))
        out = np.empty((ne, dph.shape[1] * fld.ncomp))
        _k.curve_flux(dph, self.weights, g_q, out)
        return out

    def evaluate(self, field: str, local: np.ndarray, derivative: bool = False):
        """Values (ne, nq, ncomp) on owned interface elements and arc-length derivatives."""
        fld = self.layout.fields[field]
        ph, dph = self.tabulation(fld.degree)
        u = fld.edge_values(local)[self.owned]
        val = np.einsum("qn,enk->eqk", ph, u)
        if not derivative:
            return val
        dx = np.einsum("qn,end->eqd", self.dphig, self.coords)
        speed = np.linalg.norm(dx, axis=2)
        return val, np.einsum("qn,enk->eqk", dph, u) / speed[..., None]

    def integrate(self, values_q: np.ndarray) -> float:
        """Integral over the interface of a quantity at quadrature points (collective)."""
        _, wl, _ = self.geometry()
        return self.mesh.comm.tompi4py().allreduce(float(np.sum(wl * values_q)))


class CooMatrix:
    """A PETSc AIJ matrix whose pattern is the union of element blocks (collective).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        Layout giving the global numbering of rows and columns.
    blocks : list of (ndarray, ndarray)
        For each block, the global row map (nelem, R) and column map (nelem, C); the
        values later passed to :meth:`assemble` must come in the same order, each of
        shape (nelem, R*C).
    prefix : str, optional
        Options prefix of the matrix.
    """

    def __init__(self, layout, blocks: list[tuple[np.ndarray, np.ndarray]],
                 prefix: str | None = None):
        comm = layout.mesh.comm
        # the (row, col) index of every element-matrix entry, written straight into
        # int32 arrays: no int64 temporaries of the COO length (the set-up's memory peak)
        self.shapes = [(rmap.shape[0], rmap.shape[1] * cmap.shape[1]) for rmap, cmap in blocks]
        total = sum(a * b for a, b in self.shapes)
        i = np.empty(total, np.int32)
        j = np.empty(total, np.int32)
        start = 0
        for (rmap, cmap), (ne, rc) in zip(blocks, self.shapes, strict=True):
            stop = start + ne * rc
            shape = (ne, rmap.shape[1], cmap.shape[1])
            i[start:stop].reshape(shape)[...] = rmap[:, :, None]
            j[start:stop].reshape(shape)[...] = cmap[:, None, :]
            start = stop
        n, N = layout.owned_size, layout.global_size
        mat = PETSc.Mat().create(comm=comm)
        mat.setSizes(((n, N), (n, N)))
        mat.setType(PETSc.Mat.Type.AIJ)
        if prefix:
            mat.setOptionsPrefix(prefix)
        _k.coo_preallocate(mat, i, j)
        self.nnz_entries = len(i)
        del i, j
        trim_heap()        # PETSc's sort of the COO entries: a transient of ~3x their size
        self.mat = mat

    def assemble(self, values: list[np.ndarray]) -> PETSc.Mat:
        """Refill the matrix with element values, block by block (collective)."""
        if len(values) != len(self.shapes):
            raise ValueError(f"CooMatrix.assemble: {len(self.shapes)} blocks expected, "
                             f"got {len(values)}")
        for v, shp in zip(values, self.shapes, strict=True):
            if v.shape != shp:
                raise ValueError(f"CooMatrix.assemble: block of shape {v.shape}, "
                                 f"expected {shp}")
        flat = np.concatenate([v.ravel() for v in values]) if values else np.zeros(0)
        _k.coo_set_values(self.mat, np.ascontiguousarray(flat))
        return self.mat

    def destroy(self) -> None:
        """Free the matrix (collective)."""
        self.mat.destroy()


def assemble_vector(layout, contributions: list[tuple[np.ndarray, np.ndarray]]
                    ) -> PETSc.Vec:
    """Sum element vectors into a new global vector (collective).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        Target layout.
    contributions : list of (ndarray, ndarray)
        Pairs of (local DOF map (nelem, n), element values (nelem, n)).
    """
    local = np.zeros(layout.local_size)
    for dofmap, vals in contributions:
        _k.scatter_add(local, np.ascontiguousarray(dofmap, dtype=np.int32),
                       np.ascontiguousarray(vals))
    vec = layout.create_vec()
    layout.local_to_global_add(local, vec)
    return vec


def nearest_dof(integrator: Any, field: str, point,
                cells: np.ndarray | None = None) -> np.ndarray:
    """Local index (0 or 1 entries) of the owned DOF of ``field`` nearest to ``point``.

    ``integrator``: a :class:`CellIntegrator` or a 3-D
    :class:`~pcaps.fem.assemble3d.TetIntegrator` (its ``layout`` and
    ``node_coordinates``).

    Collective.  Exactly one rank returns one index: the DOF (of the local ``cells``,
    a boolean mask; default all) whose node is closest to ``point``, ties broken by the
    lowest rank, so the choice does not depend on the partition.  Used for pressure
    point constraints (3.11).
    """
    layout = integrator.layout
    fld = layout.fields[field]
    if fld.ncomp != 1:
        raise ValueError("nearest_dof: scalar fields only")
    sel = np.ones(layout.mesh.num_cells, bool) if cells is None else np.asarray(cells, bool)
    xn = integrator.node_coordinates(field)[sel]
    xn = xn.reshape(-1, xn.shape[-1])
    owned = np.zeros(layout.local_size, dtype=bool)
    owned[layout.owned_local] = True
    dofs = fld.cell_local[sel].ravel()
    dist = np.linalg.norm(xn - np.asarray(point, float), axis=1)
    dist = np.where(owned[dofs], dist, np.inf)
    best = int(np.argmin(dist)) if len(dist) else -1
    dmin = float(dist[best]) if best >= 0 else np.inf
    mcomm = layout.mesh.comm.tompi4py()
    gmin = mcomm.allreduce(dmin, op=MPI.MIN)
    winner = mcomm.allreduce(mcomm.rank if dmin == gmin else mcomm.size,
                             op=MPI.MIN)
    if mcomm.rank == winner and best >= 0:
        return np.array([dofs[best]], dtype=np.int32)
    return np.zeros(0, dtype=np.int32)


def apply_dirichlet(layout, mat: PETSc.Mat, rhs: PETSc.Vec, local_dofs: np.ndarray,
                    local_values: np.ndarray) -> None:
    """Impose ``u[d] = value`` on local DOFs by symmetric row/column elimination.

    Collective.  ``local_values`` is a full local array; only the owned DOFs among
    ``local_dofs`` are passed to ``MatZeroRowsColumns``.
    """
    owned = np.zeros(layout.local_size, dtype=bool)
    owned[layout.owned_local] = True
    dofs = np.unique(local_dofs)
    dofs = dofs[owned[dofs]]
    rows = layout.local_to_global[dofs].astype(np.int32)
    x = layout.create_vec()
    layout.local_to_global_insert(local_values, x)
    mat.zeroRowsColumns(rows, 1.0, x, rhs)
    x.destroy()
