"""Bulk mesh motion: harmonic extension of the interface displacement, quality monitor.

The geometry of a :class:`~pcaps.mesh.plex.Mesh` is a vector Lagrange field of the
mesh's degree (P3 for the capsule runs).  :class:`MeshMotion` moves it: given the new
positions of the interface geometry nodes, the *total* displacement ``d`` of the
vertices from the reference (initial) configuration solves

    -div(c grad d) = 0 in the box,   d = 0 on the walls and on the boundary of B',
    d = d_C on C,

on the reference geometry (P1, component-wise LAPLACE kernel, Jasak-Tukovic-type
stiffening ``c = (mean |cell| / |cell|)^stiffening``, default 2, so small cells near the
membrane move almost rigidly). Cells off the membrane stay straight; cells with an edge
on C take its P3 nodes (first tried: a P3 harmonic extension of all geometry nodes; it
folds the curved maps of cells at the edge of the interface layer at D ~ 0.3 while their
corners are still fine). The operator never changes, so it is factored once; each move
is one pair of triangular solves. Before the new geometry is accepted, the quality
monitor (:func:`cell_quality`) checks every cell; a cell whose minimal scaled Jacobian
falls below ``min_scaled_jacobian`` (or whose corner triangle inverts) raises
:class:`MeshQualityError`
and leaves the old geometry in place.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.element import LagrangeTriangle
from pcaps.mesh import labels
from pcaps.mesh.quality import signed_areas
from pcaps.stepping import StepRejected


class MeshQualityError(StepRejected):
    """Raised before a cell of the moving mesh degenerates or inverts.

    A step the time stepper retries smaller where the mesh can be made anew.
    """


class CannotRemesh(MeshQualityError):
    """A new mesh around the membrane cannot be made (e.g. the capsule reached a wall).

    A smaller step does not help: the run stops (:class:`pcaps.timestepper.Stepper`).
    """

    retry = False


def cell_quality(mesh, cell_coords: np.ndarray | None = None) -> dict:
    """Quality of the curved cells (collective).

    Returns ``min_scaled_jacobian``: over all cells, ``min det J / max det J`` of the
    isoparametric map sampled at the degree-``2k`` lattice of the cell (1 for an affine
    cell, <= 0 for a folded one); ``min_signed_area``: the smallest signed area of the
    corner triangles relative to the mean; and the index of the worst local cell.
    """
    x = mesh.cell_coords if cell_coords is None else cell_coords
    el = LagrangeTriangle(mesh.order)
    m = 2 * mesh.order
    pts = np.array([(i / m, j / m) for j in range(m + 1) for i in range(m + 1 - j)])
    dphi = el.tabulate_gradients(pts)                     # (np, nn, 2)
    jac = np.einsum("cnd,pne->cpde", x, dphi)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    dmax = np.abs(det).max(axis=1)
    sj = det.min(axis=1) / np.where(dmax > 0, dmax, 1.0)
    area = signed_areas(x[:, :3])
    comm = mesh.comm.tompi4py()
    mean = comm.allreduce(float(np.abs(area).sum())) / max(mesh.global_num_cells(), 1)
    worst = int(np.argmin(sj)) if len(sj) else -1
    return {"min_scaled_jacobian": comm.allreduce(float(sj.min()) if len(sj) else 1.0,
                                                  op=MPI.MIN),
            "min_signed_area": comm.allreduce(float(area.min() / mean) if len(area)
                                              else 1.0, op=MPI.MIN),
            "worst_cell": worst}


class MeshMotion:
    """Harmonic extension of the interface displacement to the mesh (collective).

    The vertices move by a P1 harmonic extension (stiffened by ``1/|cell|``) of the
    displacement of the interface vertices, with the walls fixed; cells away from the
    membrane stay straight (affine), and the cells with an edge on C take the P3 edge
    nodes of the membrane and the blended interior node of :class:`~pcaps.mesh.plex.Mesh`.
    Build it on the reference geometry (before the mesh moves).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh whose geometry moves.
    min_scaled_jacobian : float
        Threshold of the quality monitor.
    stiffening : float
        Exponent of the cell-size stiffening (1 folded the first outer layer at the
        capsule tips at D ~ 0.32; 2 keeps the layer near the membrane almost rigid).
    prefix : str
        Options prefix of the extension solve (MUMPS LU by default).
    radius : float or None
        Confine the motion to the disc of this radius about ``center`` (mesh units):
        the vertices outside stay put, so the cells outside never change and the
        operators on them can be condensed once (:class:`pcaps.solvers.CondensedLU`).
        ``None``: the whole of B' moves.
    center : sequence of float
        Centre of the disc (mesh units).

    Attributes
    ----------
    moving_cells : ndarray of bool
        The local cells that can move (a vertex inside the disc or an edge on C): the
        others keep their reference geometry for ever.
    """

    def __init__(self, mesh, min_scaled_jacobian: float = 0.1, stiffening: float = 2.0,
                 prefix: str = "mesh_", radius: float | None = None,
                 center=(0.0, 0.0)):
        from pcaps.fem.space import FieldSpec, Layout

        self.mesh = mesh
        self.threshold = float(min_scaled_jacobian)
        self.field = mesh.geometry
        self.reference_cells = mesh.cell_coords.copy()
        self.reference_local = mesh.coordinates_local.copy()
        self.layout = lay = Layout(mesh, [FieldSpec("d", 1, 2)])
        fld = lay.fields["d"]
        self._d = fld
        ci = fa.CellIntegrator(lay, 2 * mesh.order + 2)
        area = np.abs(signed_areas(mesh.cell_coords[:, :3]))
        # the mean over all ranks' cells (a per-rank mean would scale the stiffness
        # differently on each rank: a partition-dependent extension)
        mean = mesh.comm.tompi4py().allreduce(float(area.sum())) / max(
            mesh.global_num_cells(), 1)
        self._coo = coo = fa.CooMatrix(lay, [(fld.cell_global, fld.cell_global)])
        a0 = coo.assemble([ci.matrix(fa.LAPLACE, "d", "d", (mean / area) ** stiffening)])
        self._a0 = a0.copy()          # unconstrained operator, for the lifting
        # the walls and the boundary of B' stay put: the wall strip (the resolved Stokes
        # layers of the walls, where the streaming is not solved) never moves
        fixed_tags = list(labels.WALLS) + [labels.BPRIME_BOUNDARY]
        still = [lay.boundary_dofs("d", fixed_tags)]
        if radius is not None:
            xn = ci.node_coordinates("d")                          # (nc, 3, 2)
            far = np.linalg.norm(xn - np.asarray(center, float), axis=-1) > radius
            still.append(fld.cell_local.reshape(len(xn), 3, 2)[far].ravel())
        still_dofs = np.unique(np.concatenate(still))
        self.fixed = np.unique(np.concatenate([still_dofs, fld.edge_local.ravel()]))
        free = np.ones(lay.local_size, bool)
        free[still_dofs] = False
        free[fld.edge_local.ravel()] = True
        self.moving_cells = free[fld.cell_local].any(axis=1)
        self.radius = radius
        owned = np.zeros(lay.local_size, bool)
        owned[lay.owned_local] = True
        self._fixed_owned = self.fixed[owned[self.fixed]]
        a0.zeroRowsColumns(lay.local_to_global[self._fixed_owned].astype(np.int32), 1.0)
        self._mat = a0
        self._ksp = solvers.direct_solver(a0, prefix, mesh.comm)
        self.last_quality = cell_quality(mesh)

    def destroy(self) -> None:
        """Free the solver, the operators and the layout (collective)."""
        solvers.destroy(self._ksp, self._a0)
        self._coo.destroy()
        self.layout.destroy()

    def reference_interface(self) -> np.ndarray:
        """Return the reference interface geometry nodes per element (ne, k+1, 2)."""
        return self.field.edge_values(self.reference_local)

    def move(self, interface_positions: np.ndarray, check: bool = True) -> dict:
        """Move the mesh so that the interface nodes are at ``interface_positions``.

        ``interface_positions`` has shape (nedges, k+1, 2) in the order of
        ``mesh.geometry.edge_local`` (all local interface elements, ghosts included, with
        values consistent across ranks).  Returns the quality of the new geometry.
        Raises :class:`MeshQualityError` (geometry unchanged) if it is below threshold.
        """
        lay, mesh = self.layout, self.mesh
        pos = np.asarray(interface_positions)
        disp = pos - self.reference_interface()
        d = np.zeros(lay.local_size)
        d[self._d.edge_local.ravel()] = disp[:, :2].reshape(-1)
        dvec = lay.create_vec()
        lay.local_to_global_insert(d, dvec)
        rhs = dvec.duplicate()
        self._a0.mult(dvec, rhs)
        rhs.scale(-1.0)
        arr = rhs.getArray()
        arr[lay.owned_global_offset[np.searchsorted(lay.owned_local, self._fixed_owned)]] = \
            d[self._fixed_owned]
        sol = lay.create_vec()
        solvers.solve(self._ksp, rhs, sol, detail="mesh motion")
        dv = self._d.cell_values(lay.global_to_local(sol))            # (nc, 3, 2)
        solvers.destroy(dvec, rhs, sol)
        xv = self.reference_cells[:, :3] + dv
        el = LagrangeTriangle(mesh.order)
        bary = np.stack([1 - el.nodes[:, 0] - el.nodes[:, 1], el.nodes[:, 0],
                         el.nodes[:, 1]], axis=1)
        straight = np.einsum("nv,cvd->cnd", bary, xv)
        loc = np.zeros(mesh.geometry_layout.local_size)
        self.field.set_cell_values(loc, straight)
        loc[self.field.edge_local.ravel()] = pos.reshape(-1)
        new = self.field.cell_values(loc).copy()
        if mesh.order == 3:
            new[:, 9] = 0.25 * new[:, 3:9].sum(axis=1) - new[:, 0:3].sum(axis=1) / 6.0
        # the cells that cannot move keep their reference geometry bit for bit
        new[~self.moving_cells] = self.reference_cells[~self.moving_cells]
        quality = cell_quality(mesh, new)
        if check and (quality["min_scaled_jacobian"] < self.threshold
                      or quality["min_signed_area"] <= 0.0):
            raise MeshQualityError(
                f"mesh motion would degrade a cell below the quality threshold: min scaled "
                f"Jacobian {quality['min_scaled_jacobian']:.3g} (threshold "
                f"{self.threshold:g}), min signed corner area {quality['min_signed_area']:.3g}"
                f"; remesh or use a smaller step (the geometry was left unchanged)")
        mesh.set_geometry(new)
        if check:
            self.last_quality = quality          # the quality of the accepted geometry
        return quality
