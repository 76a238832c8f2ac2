"""The discrete membrane as one object: its nodes, their numbering, their fields.

The membrane is the closed curve of P3 interface elements of the mesh.  Its nodes
(vertices and the two interior nodes of each element) carry the membrane's fields:
the material label ``Theta`` (the angle of the material point on the stress-free
reference circle; ``J_c`` follows from it, see :mod:`pcaps.problem`), the reference
curvature ``h0`` (2.18), the node velocity, and -- kept by the time stepper -- the
positions of earlier steps.

Numbering
---------
A :class:`MembraneState` numbers its nodes once, on the first mesh (sorted by their
coordinates, which does not depend on the partition), and keeps that numbering for the
whole run: a remesh keeps the membrane elements node by node
(:func:`pcaps.mesh.build.remesh`), and :meth:`MembraneState.attach` finds each node of
the new mesh by its position.  Per-node arrays are therefore never permuted, and the
time stepper's state (the node positions in this numbering) survives remeshing.  The
elements are traversed counter-clockwise from the element that starts at node 0
(:attr:`order`, :attr:`traversal`), also independent of the mesh and the partition.

Parallel
--------
The bulk is distributed; the membrane (hundreds of nodes) is *replicated*: the global
membrane elements are the owned interface edges of all ranks gathered in rank order
(:meth:`MembraneState.gather_elements`), and every rank holds every node, so the
membrane update is the same on every rank.  Load vectors are assembled over owned edges
only (:attr:`own_nodes`).  Collective methods say so.
"""

from __future__ import annotations

import numpy as np
from mpi4py.MPI import MAX as _MPI_MAX

from pcaps.fem.element import LagrangeLine
from pcaps.physics.curve_ale import curve_moments
from pcaps.physics.membrane import outward_normal

#: relative tolerance (to the capsule size) of a node found again after a remesh
MATCH_TOLERANCE = 1e-9


class MembraneState:
    """Topology and per-node fields of the membrane of a mesh (collective).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh whose interface elements are the membrane (P3 geometry).
    positions : ndarray (nn, 2), optional
        The positions of the nodes in their numbering (a restart: the nodes of ``mesh``
        are found among them); default: number the nodes of ``mesh`` by their sorted
        coordinates.
    """

    def __init__(self, mesh, positions: np.ndarray | None = None):
        if mesh.order != 3:
            raise ValueError("the membrane needs a P3 geometry")
        #: per-node fields (nn, ...) in the fixed node numbering
        self.nodal: dict[str, np.ndarray] = {}
        self.attach(mesh, positions)

    # -- maps -----------------------------------------------------------------------
    def attach(self, mesh, positions: np.ndarray | None = None) -> None:
        """Build the maps of ``mesh`` whose interface nodes are at ``positions``.

        Collective.  ``positions`` (nn, 2) are the node positions in this membrane's
        numbering (after a remesh: the positions on the old mesh); each interface node
        of ``mesh`` is matched to one of them within :data:`MATCH_TOLERANCE` of the
        capsule size.  Without ``positions`` the nodes are numbered by their sorted
        coordinates.
        """
        self.mesh = mesh
        self.comm = mesh.comm.tompi4py()
        self.owned = mesh.interface_edge_owned
        local_pos = mesh.geometry.edge_values(mesh.coordinates_local)    # (ne_loc, 4, 2)
        elements = self.gather_elements(local_pos)
        flat = elements.reshape(-1, 2)
        if positions is None:
            positions, inverse = np.unique(flat, axis=0, return_inverse=True)
            edge_nodes = inverse.reshape(-1, 4)
        else:
            positions = np.asarray(positions, float)
            edge_nodes = self._match(flat, positions).reshape(-1, 4)
        self.nn = len(positions)
        if len(np.unique(edge_nodes)) != self.nn:
            raise RuntimeError("the mesh's membrane does not have the membrane's nodes")
        self.edge_nodes = edge_nodes
        self.loc_nodes = self._match(local_pos.reshape(-1, 2), positions).reshape(-1, 4)
        self.own_nodes = self.loc_nodes[self.owned]
        ne = len(edge_nodes)
        start, end = edge_nodes[:, 0], edge_nodes[:, 1]
        by_start = {int(n): e for e, n in enumerate(start)}
        nxt = np.array([by_start[int(n)] for n in end])
        # traversal: the elements in order around the curve from the one that starts at
        # the vertex of smallest node number; each node's position 0..N-1
        order = [int(np.argmin(start))]
        for _ in range(ne - 1):
            order.append(int(nxt[order[-1]]))
        self.order = np.array(order)
        self.traversal = np.zeros(self.nn)
        for k, e in enumerate(self.order):
            self.traversal[edge_nodes[e, [0, 2, 3]]] = 3 * k + np.arange(3)

    def _match(self, points: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        """Index of the node at each point (they must coincide)."""
        dist = np.linalg.norm(points[:, None] - nodes[None], axis=2)
        match = np.argmin(dist, axis=1)
        gap = float(dist[np.arange(len(match)), match].max()) if len(match) else 0.0
        size = float(np.ptp(nodes, axis=0).max())
        if gap > MATCH_TOLERANCE * size:
            raise RuntimeError(f"the mesh changed the membrane nodes (gap {gap:.3g})")
        return match

    # -- gathering --------------------------------------------------------------------
    def gather_elements(self, per_local_edge: np.ndarray) -> np.ndarray:
        """Values per global membrane element from values per local edge (collective).

        ``per_local_edge`` (ne_local, 4, ...) in the order of the geometry layout's
        interface edges; the owned edges of all ranks are gathered in rank order.
        """
        own = np.asarray(per_local_edge)[self.owned]
        if self.comm.size == 1:
            return own
        return np.concatenate(self.comm.allgather(own))

    def nodes_of(self, per_element: np.ndarray) -> np.ndarray:
        """Per-node values (nn, ...) from values at the slots of the global elements."""
        out = np.zeros((self.nn,) + per_element.shape[2:])
        out[self.edge_nodes.ravel()] = per_element.reshape((-1,) + per_element.shape[2:])
        return out

    def node_values(self, field, local: np.ndarray) -> np.ndarray:
        """Values of a P3 bulk field at the membrane nodes (nn, ncomp) (collective).

        ``field``: a :class:`~pcaps.fem.space.Field` of degree 3, ``local`` its layout's
        local array.
        """
        return self.nodes_of(self.gather_elements(field.edge_values(local)))

    def node_average(self, per_owned_edge: np.ndarray) -> np.ndarray:
        """Average per-owned-edge nodal values (ne_own, 4) into per-node values (collective).

        Nodes shared by two elements get the mean of their two values.
        """
        per_element = np.asarray(per_owned_edge)
        if self.comm.size > 1:
            per_element = np.concatenate(self.comm.allgather(per_element))
        total = np.zeros(self.nn)
        count = np.zeros(self.nn)
        np.add.at(total, self.edge_nodes.ravel(), per_element.ravel())
        np.add.at(count, self.edge_nodes.ravel(), 1.0)
        return total / count

    def allmax(self, values: np.ndarray) -> float:
        """Maximum over all ranks (0 where empty) (collective)."""
        return self.comm.allreduce(float(np.max(values, initial=0.0)), op=_MPI_MAX)

    # -- geometry -------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """Return the current positions of the nodes (nn, 2), from the mesh (collective)."""
        g = self.mesh.geometry
        return self.nodes_of(self.gather_elements(g.edge_values(self.mesh.coordinates_local)))

    def local_slots(self, per_node: np.ndarray) -> np.ndarray:
        """Per-node values at the slots of the local interface edges (ne_loc, 4, ...)."""
        return per_node[self.loc_nodes]

    def elements(self, values: np.ndarray | None = None) -> np.ndarray:
        """Per-node ``values`` (default: positions) per curve element, counter-clockwise.

        Returns shape (ne, 4, ...) with consecutive elements in order around the
        membrane, node order start, end, interior (as :class:`NodalCurve` expects).
        Collective when ``values`` is None.
        """
        values = self.positions() if values is None else values
        return values[self.edge_nodes[self.order]]

    def frame(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the unit tangents and outward normals at the nodes, (nn, 2) each.

        At the vertices the tangents of the two elements are averaged.
        """
        line = LagrangeLine(3)
        pos_e = positions[self.edge_nodes]
        dx = np.einsum("ma,ead->emd", line.tabulate_derivatives(line.nodes), pos_e)
        dx /= np.linalg.norm(dx, axis=2)[..., None]
        tan = np.zeros((self.nn, 2))
        np.add.at(tan, self.edge_nodes.ravel(), dx.reshape(-1, 2))
        tan /= np.linalg.norm(tan, axis=1)[:, None]
        return tan, outward_normal(tan)

    def enclosed_area(self, positions: np.ndarray) -> tuple[float, np.ndarray]:
        """Area enclosed by the P3 curve through ``positions`` and its centroid.

        Not collective (the membrane is replicated); exact for the polynomial curve
        (:func:`pcaps.physics.curve_ale.curve_moments`), so this is the area the mesh's
        inner cells have once the mesh follows the nodes.
        """
        area, cx, cy = curve_moments(positions[self.edge_nodes])
        return float(area), np.array([cx, cy])

    def area_rate(self, positions: np.ndarray, velocity: np.ndarray) -> float:
        """``dA/dt = oint V . n ds`` of the curve through ``positions`` moving with ``velocity``.

        Not collective.  ``velocity`` (nn, 2) at the nodes, interpolated along the
        elements as the positions are (P3).
        """
        return float(curve_moments(positions[self.edge_nodes],
                                   velocity=velocity[self.edge_nodes])[3])

    def element_labels(self, labels: np.ndarray, nodes: np.ndarray | None = None
                       ) -> np.ndarray:
        """Labels per element (ne, 4), unwrapped relative to the start node.

        ``nodes``: the elements' nodes (default the global membrane elements).
        """
        lab = labels[self.edge_nodes if nodes is None else nodes]
        return lab[:, :1] + np.mod(lab - lab[:, :1] + np.pi, 2 * np.pi) - np.pi

    # -- checkpoints ------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Node positions and per-node fields in node order (collective)."""
        out = {"positions": self.positions()}
        out.update({f"nodal_{k}": v for k, v in self.nodal.items()})
        return out

    def restore_fields(self, state: dict) -> None:
        """Set the per-node fields from :meth:`state` (node order unchanged)."""
        self.nodal = {k[len("nodal_"):]: np.asarray(v, float) for k, v in state.items()
                      if k.startswith("nodal_")}

