"""Conforming triangle meshes of the cavity, the wall strip and the capsule, by gmsh.

The cavity ``B = [0, Lx] x [0, Ly]`` is split into three regions (tags of
:mod:`pcaps.mesh.labels`): the capsule ``INNER`` (bounded by the membrane curve
``INTERFACE``, an exact circle or ellipse), the outer fluid ``OUTER`` inside the
rectangle ``B'`` (boundary ``BPRIME_BOUNDARY``, at distance ``wall_layer`` inside the
walls) and the ``WALL_STRIP`` between ``B'`` and the walls. The interface and ``B'``
are curve loops of separate surfaces, so the mesh is conforming to both.

Construction
------------
* The geometry is built with gmsh's built-in kernel in scaled *model units*
  (a power of ten of metres: micrometres for a 100 um cavity) so that gmsh's absolute
  tolerances stay meaningful. The mesh is written in metres through
  ``Mesh.ScalingFactor``; gmsh 4.8 scales the nodes but writes the ``$Entities``
  section (point coordinates, bounding boxes) wrongly, so that section is rewritten
  in metres after writing.
* The membrane is four exact ``Ellipse`` (or ``Circle``) arcs: mesh nodes of every
  order are placed on the exact curve.
* Interface size: ``h0 = min(interface_size, interface_layer / interface_layer_cells)``
  up to ``interface_layer`` from the curve on both sides, then
  ``h0 + (growth - 1) (d - interface_layer)`` up to ``bulk_size`` (a ``Distance`` +
  ``Threshold`` field).
* Walls, ``wall_grading = "isotropic"``: the same kind of field from the four walls
  (exact ``MathEval`` distances) with ``h1 = wall_layer_thickness / wall_layer_cells``
  up to ``wall_layer_thickness``.
* Walls, ``wall_grading = "anisotropic"``: a *structured tensor-product layer*. The
  breakpoints ``0 < w < ... < T`` (and their mirror images at the far walls) split the
  cavity into a grid of rectangles (usually 5 x 5 with a wall strip, 3 x 3 without;
  ``B'`` is made of grid lines). All of them
  but the central one are transfinite patches meshed as triangles: across the layer
  the node spacing starts at ``h1`` at the wall and grows geometrically (ratio
  ``growth``, slightly less inside ``[0, w]`` so that ``B'`` is a grid line) until it
  reaches the tangential spacing ``h_t`` (``bulk_size``) at depth ``T``; along the
  walls the spacing is uniform ``h_t``; the four corner blocks are graded in both
  directions, so the corners are resolved consistently. The central rectangle
  ``[T, Lx - T] x [T, Ly - T]`` holds the capsule and is meshed unstructured
  (Frontal-Delaunay) with the interface size field. gmsh's ``BoundaryLayer`` field
  was rejected: in gmsh 4.8 a 2-D boundary layer on the walls next to the embedded
  ``B'`` rectangle ends in "intersections in the 1D mesh / Edge not recovered" and
  aborts the whole process (a C++ ``terminate``), even when the layer is thinner than
  the strip. If the capsule is too close to a wall for a layer that grows to
  ``bulk_size`` (its refined zone would meet the layer), ``h_t`` is reduced until it
  fits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcaps.mesh import labels
from pcaps.mesh.quality import (
    edge_lengths,
    gather_vertices,
    signed_areas,
    triangle_quality,
    unique_edges,
)

__all__ = [
    "EllipseSpec",
    "PolygonSpec",
    "MeshSpec",
    "MeshStats",
    "WALL_GRADINGS",
    "generate_msh",
]

#: Allowed values of :attr:`MeshSpec.wall_grading`.
WALL_GRADINGS = ("anisotropic", "isotropic")


# --------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class EllipseSpec:
    """An elliptic (or circular) capsule membrane.

    Parameters
    ----------
    center : tuple of float
        Centre ``(x, y)`` in metres.
    a1, a2 : float
        Semi-axes in metres, ``a1 >= a2 > 0``; ``a1 == a2`` is a circle.
    theta : float
        Angle of the major axis (semi-axis ``a1``) from ``+x``, in radians.
    """

    center: tuple[float, float]
    a1: float
    a2: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        c = tuple(float(v) for v in self.center)
        if len(c) != 2:
            raise ValueError(f"EllipseSpec.center must be (x, y), got {self.center!r}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "a1", float(self.a1))
        object.__setattr__(self, "a2", float(self.a2))
        object.__setattr__(self, "theta", float(self.theta))
        if not (self.a2 > 0.0 and math.isfinite(self.a1)):
            raise ValueError(f"EllipseSpec semi-axes must be > 0, got {self.a1}, {self.a2}")
        if self.a1 < self.a2:
            raise ValueError(
                f"EllipseSpec needs a1 >= a2 (a1 is the major semi-axis), got "
                f"a1={self.a1}, a2={self.a2}"
            )

    @property
    def is_circle(self) -> bool:
        """Whether the two semi-axes are equal."""
        return self.a1 == self.a2

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the unit vectors of the major and the minor axis.

        Returns
        -------
        e1, e2 : numpy.ndarray, shape (2,)
            ``e1 = (cos theta, sin theta)``, ``e2 = (-sin theta, cos theta)``.
        """
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([c, s]), np.array([-s, c])

    def half_extents(self) -> tuple[float, float]:
        """Half-widths of the axis-aligned bounding box.

        Returns
        -------
        ex, ey : float
            The ellipse spans ``[cx - ex, cx + ex] x [cy - ey, cy + ey]`` exactly.
        """
        c, s = math.cos(self.theta), math.sin(self.theta)
        ex = math.sqrt((self.a1 * c) ** 2 + (self.a2 * s) ** 2)
        ey = math.sqrt((self.a1 * s) ** 2 + (self.a2 * c) ** 2)
        return ex, ey

    def implicit(self, xy: np.ndarray) -> np.ndarray:
        """Evaluate ``(u / a1)^2 + (v / a2)^2 - 1`` in the ellipse frame.

        Parameters
        ----------
        xy : numpy.ndarray, shape (n, >=2)
            Points in metres.

        Returns
        -------
        numpy.ndarray, shape (n,)
            Zero on the curve, negative inside, positive outside.
        """
        p = np.asarray(xy, dtype=np.float64)[:, :2] - np.asarray(self.center)
        e1, e2 = self.axes()
        u = p @ e1
        v = p @ e2
        return (u / self.a1) ** 2 + (v / self.a2) ** 2 - 1.0

    @property
    def area(self) -> float:
        """Enclosed area ``pi a1 a2`` in square metres."""
        return math.pi * self.a1 * self.a2

    @property
    def perimeter(self) -> float:
        """Perimeter in metres (Ramanujan's second approximation, exact for a circle)."""
        a, b = self.a1, self.a2
        hh = ((a - b) / (a + b)) ** 2
        return math.pi * (a + b) * (1.0 + 3.0 * hh / (10.0 + math.sqrt(4.0 - 3.0 * hh)))


@dataclass(frozen=True)
class PolygonSpec:
    """A membrane given by its mesh vertices (a closed polygon, counter-clockwise).

    Used to remesh around a deformed capsule: gmsh meshes each side as exactly one
    element, so the new mesh has the same interface vertices (and, with the curved nodes
    of :class:`~pcaps.mesh.curve.NodalCurve`, the same membrane discretization) as the
    old one.

    Parameters
    ----------
    center : tuple of float
        A point inside the capsule (metres), the centre of the capsule's frame.
    points : array_like, shape (n, 2)
        The vertices in counter-clockwise order (metres), ``n >= 3``.
    """

    center: tuple[float, float]
    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError(f"PolygonSpec.points must be (n >= 3, 2), got {pts.shape}")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        object.__setattr__(self, "center", tuple(float(v) for v in self.center))
        if self.area <= 0.0:
            raise ValueError("PolygonSpec.points must run counter-clockwise")

    @property
    def is_circle(self) -> bool:
        """Never a circle (kept for the interface of :class:`EllipseSpec`)."""
        return False

    def half_extents(self) -> tuple[float, float]:
        """Half-widths of a box centred at ``center`` that contains the polygon."""
        d = np.abs(np.asarray(self.points) - np.asarray(self.center))
        return float(d[:, 0].max()), float(d[:, 1].max())

    @property
    def area(self) -> float:
        """Enclosed area of the polygon (shoelace formula)."""
        x, y = np.asarray(self.points).T
        return float(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    @property
    def perimeter(self) -> float:
        """Length of the polygon."""
        p = np.asarray(self.points)
        return float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())


@dataclass(frozen=True)
class MeshSpec:
    """Geometry and resolution of a cavity mesh (all lengths in metres).

    Parameters
    ----------
    Lx, Ly : float
        Cavity size; the cavity is ``[0, Lx] x [0, Ly]``.
    interface : EllipseSpec or None
        The capsule membrane, or ``None`` for an empty cavity (no ``INTERFACE``, no
        ``INNER``).
    wall_layer : float
        Width of the wall strip between the walls and ``B'``; 0 means no strip, no
        ``BPRIME_BOUNDARY`` and no ``WALL_STRIP``.
    interface_size : float
        Target element size on the membrane.
    interface_layer : float
        Thickness resolved on both sides of the membrane.
    interface_layer_cells : int
        Cells across ``interface_layer``; the size within the layer is
        ``min(interface_size, interface_layer / interface_layer_cells)``.
    wall_layer_thickness : float
        Thickness resolved at the four walls.
    wall_layer_cells : int
        Cells across ``wall_layer_thickness``; the first cell at the walls is
        ``wall_layer_thickness / wall_layer_cells`` high.
    wall_grading : {"anisotropic", "isotropic"}
        Structured anisotropic layer along the walls, or isotropic refinement.
    growth : float
        Geometric growth factor (> 1) of the cell size away from a layer: the size
        grows like ``h + (growth - 1) d``.
    bulk_size : float
        Element size far from the walls and the membrane.
    """

    Lx: float
    Ly: float
    interface: EllipseSpec | PolygonSpec | None
    wall_layer: float
    interface_size: float
    interface_layer: float
    interface_layer_cells: int
    wall_layer_thickness: float
    wall_layer_cells: int
    wall_grading: str
    growth: float
    bulk_size: float

    def __post_init__(self) -> None:
        for name in (
            "Lx",
            "Ly",
            "interface_size",
            "interface_layer",
            "wall_layer_thickness",
            "bulk_size",
        ):
            v = float(getattr(self, name))
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"MeshSpec.{name} must be a finite number > 0, got {v}")
            object.__setattr__(self, name, v)
        w = float(self.wall_layer)
        if not (w >= 0.0 and 2.0 * w < min(self.Lx, self.Ly)):
            raise ValueError(f"MeshSpec.wall_layer must be >= 0 and < min(Lx, Ly)/2, got {w}")
        object.__setattr__(self, "wall_layer", w)
        g = float(self.growth)
        if not (1.0 < g <= 4.0):
            raise ValueError(f"MeshSpec.growth must be in (1, 4], got {g}")
        object.__setattr__(self, "growth", g)
        for name in ("interface_layer_cells", "wall_layer_cells"):
            n = getattr(self, name)
            if isinstance(n, bool) or int(n) != n or int(n) < 1:
                raise ValueError(f"MeshSpec.{name} must be an integer >= 1, got {n!r}")
            object.__setattr__(self, name, int(n))
        if self.wall_grading not in WALL_GRADINGS:
            raise ValueError(
                f"MeshSpec.wall_grading must be one of {WALL_GRADINGS}, got {self.wall_grading!r}"
            )
        if self.interface is not None:
            self._check_capsule_inside()

    def _check_capsule_inside(self) -> None:
        """Raise if the capsule does not fit inside ``B'`` (or the cavity)."""
        assert self.interface is not None
        gap = self.capsule_clearance() - self.wall_layer
        if gap < self.interface_cell_size:
            where = "B' (the wall strip)" if self.wall_layer > 0 else "the walls"
            raise ValueError(
                f"the capsule must stay at least one interface cell "
                f"({self.interface_cell_size:.3g} m) inside {where}; its gap is "
                f"{gap:.3g} m"
            )

    @property
    def interface_cell_size(self) -> float:
        """Element size ``h0`` within the interface layer (metres)."""
        return min(
            self.interface_size,
            self.interface_layer / self.interface_layer_cells,
            self.bulk_size,
        )

    @property
    def wall_cell_size(self) -> float:
        """First cell height ``h1`` at the walls (metres)."""
        return self.wall_layer_thickness / self.wall_layer_cells

    def capsule_clearance(self) -> float:
        """Smallest distance from the capsule to a wall (``inf`` without a capsule)."""
        if self.interface is None:
            return math.inf
        ex, ey = self.interface.half_extents()
        cx, cy = self.interface.center
        return min(cx - ex, self.Lx - cx - ex, cy - ey, self.Ly - cy - ey)

    @classmethod
    def from_scene(cls, scene: Any) -> MeshSpec:
        """Build the spec of a scene.

        Parameters
        ----------
        scene : object
            A resolved scene: ``scene["section.key"]`` gives a value and
            ``scene.derived`` is a mapping with ``Lx_m``, ``Ly_m``, ``a1_m``,
            ``a2_m``. Keys read: ``capsule.kind`` (``"none"``: no interface),
            ``capsule.center_m`` (``None``: cavity centre),
            ``capsule.orientation_rad``, ``domain.wall_layer_m``,
            ``mesh.interface_size_m``, ``mesh.interface_layer_m``,
            ``mesh.interface_layer_cells``, ``mesh.wall_layer_thickness_m``,
            ``mesh.wall_layer_cells``, ``mesh.wall_grading``, ``mesh.growth``,
            ``mesh.bulk_size_m``.

        Returns
        -------
        MeshSpec
        """
        derived: Mapping[str, Any] = scene.derived
        lx = float(derived["Lx_m"])
        ly = float(derived["Ly_m"])
        interface: EllipseSpec | None = None
        if str(scene["capsule.kind"]) != "none":
            center = scene["capsule.center_m"]
            if center is None:
                center = (0.5 * lx, 0.5 * ly)
            interface = EllipseSpec(
                center=(float(center[0]), float(center[1])),
                a1=float(derived["a1_m"]),
                a2=float(derived["a2_m"]),
                theta=float(scene["capsule.orientation_rad"]),
            )
        return cls(
            Lx=lx,
            Ly=ly,
            interface=interface,
            wall_layer=float(scene["domain.wall_layer_m"]),
            interface_size=float(scene["mesh.interface_size_m"]),
            interface_layer=float(scene["mesh.interface_layer_m"]),
            interface_layer_cells=int(scene["mesh.interface_layer_cells"]),
            wall_layer_thickness=float(scene["mesh.wall_layer_thickness_m"]),
            wall_layer_cells=int(scene["mesh.wall_layer_cells"]),
            wall_grading=str(scene["mesh.wall_grading"]),
            growth=float(scene["mesh.growth"]),
            bulk_size=float(scene["mesh.bulk_size_m"]),
        )


# --------------------------------------------------------------------------- stats


@dataclass
class MeshStats:
    """Size and quality of a generated mesh (lengths in metres).

    Counts refer to the straight-sided (P1) skeleton: ``nvertices`` are the cell
    corners, high-order geometry nodes are not counted.

    Attributes
    ----------
    ncells, nvertices, nedges : int
        Triangles, corner vertices and unique edges.
    min_edge, max_edge : float
        Shortest and longest edge.
    worst_quality : float
        Minimum over cells of ``4 sqrt(3) area / sum(edge^2)`` (1 = equilateral).
    min_interface_cell_size : float or None
        Smallest diameter (longest edge) of the cells that have an edge on the
        membrane; ``None`` without a capsule.
    region_cells : dict of int to int
        Cells per surface tag (``INNER``, ``OUTER``, ``WALL_STRIP``).
    interface_vertices, interface_edges : int
        Vertices and edges of the membrane polygon (equal for a closed curve).
    order : int
        Geometry order of the elements written.
    wall_layer_depth : float or None
        Depth ``T`` of the structured anisotropic wall layer; ``None`` if isotropic.
    wall_tangential_size : float or None
        Spacing along the walls in the anisotropic layer; ``None`` if isotropic.
    time_s : float
        Wall time of the generation (geometry, meshing, writing).
    """

    ncells: int
    nvertices: int
    nedges: int
    min_edge: float
    max_edge: float
    worst_quality: float
    min_interface_cell_size: float | None
    region_cells: dict[int, int] = field(default_factory=dict)
    interface_vertices: int = 0
    interface_edges: int = 0
    order: int = 1
    wall_layer_depth: float | None = None
    wall_tangential_size: float | None = None
    time_s: float = 0.0

    def dof_counts(self, k: int, ncomp: int = 1) -> int:
        """Count the DOFs of continuous Lagrange ``Pk`` on the whole mesh.

        Parameters
        ----------
        k : int
            Polynomial degree, ``k >= 1``.
        ncomp : int
            Components (2 for a vector field in 2-D).

        Returns
        -------
        int
            ``ncomp * (V + (k-1) E + (k-1)(k-2)/2 C)``.
        """
        _check_degree(k)
        per = self.nvertices + (k - 1) * self.nedges + (k - 1) * (k - 2) // 2 * self.ncells
        return ncomp * per

    def interface_dof_counts(self, k: int, ncomp: int = 1) -> int:
        """Count the DOFs of continuous ``Pk`` on the membrane curve.

        ``ncomp * (V_C + (k-1) E_C)``; 0 without a capsule.  ``k`` and ``ncomp`` as for
        :meth:`dof_counts`.
        """
        _check_degree(k)
        return ncomp * (self.interface_vertices + (k - 1) * self.interface_edges)

    def discontinuous_dof_counts(self, k: int, ncomp: int = 1) -> int:
        """Count the DOFs of ``Pk`` continuous except across the membrane.

        :meth:`dof_counts` plus the DOFs on the membrane vertices and edges, which exist
        once per side (:meth:`interface_dof_counts`); ``k`` and ``ncomp`` as for
        :meth:`dof_counts`.
        """
        return self.dof_counts(k, ncomp) + self.interface_dof_counts(k, ncomp)

    def format_table(self) -> str:
        """Return a human-readable multi-line summary.

        Returns
        -------
        str
            Counts, edge lengths, quality, cells per region and the DOF counts of
            the spaces pcaps uses.
        """
        names = {**labels.SURFACE_NAMES}
        rows: list[tuple[str, str]] = [
            ("cells", f"{self.ncells}"),
            ("vertices", f"{self.nvertices}"),
            ("edges", f"{self.nedges}"),
            ("geometry order", f"{self.order}"),
            ("edge length min / max", f"{self.min_edge:.4g} m / {self.max_edge:.4g} m"),
            (
                "worst quality",
                f"{self.worst_quality:.4f}  (4 sqrt(3) A / sum l^2, 1 = equilateral)",
            ),
        ]
        if self.wall_layer_depth is not None:
            rows.append(
                (
                    "wall layer",
                    f"anisotropic, depth {self.wall_layer_depth:.4g} m, "
                    f"spacing along walls {self.wall_tangential_size:.4g} m",
                )
            )
        else:
            rows.append(("wall layer", "isotropic"))
        if self.min_interface_cell_size is not None:
            rows.append(
                (
                    "interface",
                    f"{self.interface_edges} edges, smallest adjacent cell "
                    f"{self.min_interface_cell_size:.4g} m",
                )
            )
        for tag in sorted(self.region_cells):
            rows.append(
                (f"cells in {names.get(tag, str(tag))} ({tag})", f"{self.region_cells[tag]}")
            )
        rows += [
            ("DOFs P3 vector", f"{self.dof_counts(3, 2)}"),
            ("DOFs P2", f"{self.dof_counts(2)}"),
            ("DOFs P2 discontinuous at interface", f"{self.discontinuous_dof_counts(2)}"),
            ("DOFs P3 on interface curve", f"{self.interface_dof_counts(3)}"),
            (
                "DOFs streaming (P3 vector + P2 disc.)",
                f"{self.dof_counts(3, 2) + self.discontinuous_dof_counts(2)}",
            ),
            (
                "DOFs acoustics (P3 vector + P2) x re/im",
                f"{2 * (self.dof_counts(3, 2) + self.dof_counts(2))}",
            ),
            ("generation time", f"{self.time_s:.2f} s"),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _check_degree(k: int) -> None:
    if isinstance(k, bool) or int(k) != k or k < 1:
        raise ValueError(f"polynomial degree must be an integer >= 1, got {k!r}")


# ------------------------------------------------------------------ wall layer plan


@dataclass(frozen=True)
class _Segment:
    """One interval of the 1-D layer distribution, from the wall outward."""

    length: float  # model units
    ncells: int
    ratio: float  # cell-size ratio between neighbours, >= 1 away from the wall


@dataclass(frozen=True)
class _LayerPlan:
    """Distribution across the anisotropic wall layer (model units)."""

    segments: tuple[_Segment, ...]
    bprime_index: int  # breakpoint index of B' (0: no B')
    tangential: float  # spacing along the walls

    @property
    def depth(self) -> float:
        return sum(s.length for s in self.segments)


def _geometric_sum(h: float, r: float, n: int) -> float:
    """Total length of ``n`` cells ``h, h r, ..., h r^(n-1)``."""
    if n <= 0:
        return 0.0
    if r == 1.0:
        return h * n
    return h * (r**n - 1.0) / (r - 1.0)


def _cells_until(h: float, r: float, cap: float) -> int:
    """Count the cells ``h r^k`` (``k = 0, 1, ...``) not exceeding ``cap``."""
    if h > cap * (1.0 + 1e-9):
        return 0
    return int(math.floor(math.log(cap / h) / math.log(r) + 1e-9)) + 1


def _fit_ratio(length: float, h: float, n: int, rmax: float) -> float:
    """Ratio ``r`` in ``[1, rmax]`` with ``n`` cells from ``h`` summing to ``length``."""
    if n <= 1 or h * n >= length:
        return 1.0
    lo, hi = 1.0, rmax
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _geometric_sum(h, mid, n) < length:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _plan_layer(w: float, h1: float, g: float, ht: float) -> _LayerPlan:
    """1-D distribution across the wall layer, from the wall to depth ``T``.

    Inside the strip ``[0, w]`` the first cell is ``h1`` (or ``w`` if the strip is
    thinner) and the ratio the value ``<= g`` that puts a node exactly on ``w`` with
    the fewest cells; beyond it the cells continue with ratio ``g`` while they do not
    exceed ``ht``. A strip wider than the whole graded layer is graded up to ``ht``
    and then filled with cells of about ``ht``.
    """
    segs: list[_Segment] = []
    bidx = 0
    if w > 0.0:
        n_nat = _cells_until(h1, g, ht)
        t_nat = _geometric_sum(h1, g, n_nat)
        if n_nat > 0 and t_nat + ht <= w:
            # wide strip: graded up to ht, then uniform up to B'
            segs.append(_Segment(t_nat, n_nat, g))
            rest = w - t_nat
            segs.append(_Segment(rest, max(1, math.ceil(rest / ht - 1e-9)), 1.0))
            bidx = 2
        else:
            n1 = 1
            while _geometric_sum(h1, g, n1) < w * (1.0 - 1e-12):
                n1 += 1
            r1 = _fit_ratio(w, h1, n1, g)
            segs.append(_Segment(w, n1, r1))
            bidx = 1
            last = w if n1 == 1 else h1 * r1 ** (n1 - 1)
            nxt = last * g
            n2 = _cells_until(nxt, g, ht)
            if n2 > 0:
                segs.append(_Segment(_geometric_sum(nxt, g, n2), n2, g))
    else:
        n = max(1, _cells_until(h1, g, ht))
        segs.append(_Segment(_geometric_sum(h1, g, n), n, g))
    return _LayerPlan(tuple(segs), bidx, ht)


def _choose_layer(spec: MeshSpec, unit: float) -> _LayerPlan:
    """Largest tangential spacing ``<= bulk_size`` whose layer fits the cavity."""
    w = spec.wall_layer / unit
    h1 = spec.wall_cell_size / unit
    g = spec.growth
    bulk = spec.bulk_size / unit
    h0 = spec.interface_cell_size / unit
    ell = spec.interface_layer / unit
    half = 0.5 * min(spec.Lx, spec.Ly) / unit
    clearance = spec.capsule_clearance() / unit

    def fits(ht: float) -> tuple[bool, _LayerPlan]:
        plan = _plan_layer(w, h1, g, ht)
        depth = plan.depth
        ok = depth + ht <= half
        if spec.interface is not None:
            # the interface field must have grown to ht where the layer ends
            reach = ell + max(ht - h0, 0.0) / (g - 1.0)
            ok = ok and depth + reach <= clearance
        return ok, plan

    ok, plan = fits(bulk)
    if ok:
        return plan
    lo = min(h0, h1, bulk)
    ok, plan_lo = fits(lo)
    if not ok:
        raise ValueError(
            "the anisotropic wall layer does not fit: the capsule is too close to a "
            "wall (or the cavity too small) for a layer graded from "
            f"{spec.wall_cell_size:.3g} m; use wall_grading='isotropic' or move the "
            "capsule"
        )
    hi = bulk
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok, p = fits(mid)
        if ok:
            lo, plan_lo = mid, p
        else:
            hi = mid
    return plan_lo


# ------------------------------------------------------------------ gmsh helpers


def _model_unit(spec: MeshSpec) -> float:
    """Power of ten of metres that makes the cavity about 100 model units wide."""
    return 10.0 ** (math.floor(math.log10(max(spec.Lx, spec.Ly))) - 2)


def _set_options(gmsh: Any, spec: MeshSpec, unit: float) -> None:
    opt = gmsh.option
    opt.setNumber("General.Terminal", 0)
    opt.setNumber("Geometry.Tolerance", 1e-10 * max(spec.Lx, spec.Ly) / unit)
    opt.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    opt.setNumber("Mesh.MeshSizeFromPoints", 0)
    opt.setNumber("Mesh.MeshSizeFromCurvature", 0)
    opt.setNumber("Mesh.MeshSizeMin", 0.0)
    opt.setNumber("Mesh.MeshSizeMax", spec.bulk_size / unit)
    opt.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay
    opt.setNumber("Mesh.RecombineAll", 0)
    opt.setNumber("Mesh.HighOrderOptimize", 0)
    opt.setNumber("Mesh.SecondOrderIncomplete", 0)
    opt.setNumber("Mesh.MshFileVersion", 4.1)
    opt.setNumber("Mesh.Binary", 0)
    opt.setNumber("Mesh.SaveAll", 0)
    opt.setNumber("Mesh.SaveParametric", 0)
    opt.setNumber("Mesh.ScalingFactor", unit)


def _add_interface(gmsh: Any, shape: EllipseSpec | PolygonSpec, unit: float) -> list[int]:
    """Add the membrane curve, counter-clockwise; return the tags of its pieces."""
    if isinstance(shape, PolygonSpec):
        return _add_polygon(gmsh, shape, unit)
    return _add_ellipse(gmsh, shape, unit)


def _add_polygon(gmsh: Any, poly: PolygonSpec, unit: float) -> list[int]:
    """Add the membrane polygon, each side one element (transfinite with 2 nodes)."""
    geo = gmsh.model.geo
    p = [geo.addPoint(x / unit, y / unit, 0.0) for x, y in poly.points]
    lines = [geo.addLine(p[i], p[(i + 1) % len(p)]) for i in range(len(p))]
    for tag in lines:
        geo.mesh.setTransfiniteCurve(tag, 2)
    return lines


def _add_ellipse(gmsh: Any, ell: EllipseSpec, unit: float) -> list[int]:
    """Add the membrane as four counter-clockwise arcs; return their tags."""
    geo = gmsh.model.geo
    cx, cy = ell.center[0] / unit, ell.center[1] / unit
    a1, a2 = ell.a1 / unit, ell.a2 / unit
    e1, e2 = ell.axes()
    c = geo.addPoint(cx, cy, 0.0)
    ends = [
        (cx + a1 * e1[0], cy + a1 * e1[1]),
        (cx + a2 * e2[0], cy + a2 * e2[1]),
        (cx - a1 * e1[0], cy - a1 * e1[1]),
        (cx - a2 * e2[0], cy - a2 * e2[1]),
    ]
    p = [geo.addPoint(x, y, 0.0) for x, y in ends]
    if ell.is_circle:
        return [geo.addCircleArc(p[i], c, p[(i + 1) % 4]) for i in range(4)]
    # the third point of an ellipse arc is any point on the major axis
    major = [p[0], p[2], p[2], p[0]]
    return [geo.addEllipseArc(p[i], c, major[i], p[(i + 1) % 4]) for i in range(4)]


def _threshold(gmsh: Any, in_field: int, hmin: float, dmin: float, g: float, hmax: float) -> int:
    """Size ``hmin`` up to ``dmin``, then ``hmin + (g-1)(d-dmin)`` capped at ``hmax``."""
    fld = gmsh.model.mesh.field
    t = fld.add("Threshold")
    fld.setNumber(t, "InField", in_field)
    fld.setNumber(t, "SizeMin", hmin)
    fld.setNumber(t, "SizeMax", hmax)
    fld.setNumber(t, "DistMin", dmin)
    fld.setNumber(t, "DistMax", dmin + max(hmax - hmin, 0.0) / (g - 1.0) + 1e-12 * hmax)
    return t


def _interface_field(gmsh: Any, spec: MeshSpec, arcs: list[int], unit: float) -> int:
    assert spec.interface is not None
    fld = gmsh.model.mesh.field
    ell = spec.interface
    d = fld.add("Distance")
    fld.setNumbers(d, "CurvesList", arcs)
    # sample spacing <= interface_layer / 20: the distance error is below 2.5 %
    npts = math.ceil(ell.perimeter / len(arcs) / (spec.interface_layer / 20.0))
    fld.setNumber(d, "NumPointsPerCurve", int(min(max(npts, math.ceil(200 / len(arcs))), 20000)))
    return _threshold(
        gmsh,
        d,
        spec.interface_cell_size / unit,
        spec.interface_layer / unit,
        spec.growth,
        spec.bulk_size / unit,
    )


def _line_fields(
    gmsh: Any, lines: list[tuple[str, float]], h: float, dmin: float, g: float, hmax: float
) -> list[int]:
    """Threshold fields from straight lines ``x = c`` / ``y = c`` (exact distances).

    ``lines`` holds ``(expression, c)`` pairs such as ``("x", c)`` for the distance
    ``x - c`` or ``("-x", c)`` for ``c - x``.
    """
    fld = gmsh.model.mesh.field
    out = []
    for expr, c in lines:
        m = fld.add("MathEval")
        sign = "-" if expr.startswith("-") else ""
        var = expr.lstrip("-")
        fexpr = f"{c!r} - {var}" if sign else f"{var} - {c!r}"
        fld.setString(m, "F", fexpr)
        out.append(_threshold(gmsh, m, h, dmin, g, hmax))
    return out


def _background(gmsh: Any, fields: list[int]) -> None:
    if not fields:
        return
    fld = gmsh.model.mesh.field
    if len(fields) == 1:
        fld.setAsBackgroundMesh(fields[0])
        return
    m = fld.add("Min")
    fld.setNumbers(m, "FieldsList", fields)
    fld.setAsBackgroundMesh(m)


def _physical(gmsh: Any, dim: int, tags: list[int], tag: int, name: str) -> None:
    if tags:
        gmsh.model.addPhysicalGroup(dim, tags, tag)
        gmsh.model.setPhysicalName(dim, tag, name)


def _build_isotropic(gmsh: Any, spec: MeshSpec, unit: float) -> dict[str, Any]:
    geo = gmsh.model.geo
    lx, ly, w = spec.Lx / unit, spec.Ly / unit, spec.wall_layer / unit

    def rect(x0: float, y0: float, x1: float, y1: float) -> list[int]:
        p = [
            geo.addPoint(x0, y0, 0.0),
            geo.addPoint(x1, y0, 0.0),
            geo.addPoint(x1, y1, 0.0),
            geo.addPoint(x0, y1, 0.0),
        ]
        return [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]

    walls = rect(0.0, 0.0, lx, ly)  # bottom, right, top, left
    outer_loop = geo.addCurveLoop(walls)
    bprime: list[int] = []
    arcs: list[int] = []
    surf: dict[int, list[int]] = {labels.INNER: [], labels.OUTER: [], labels.WALL_STRIP: []}
    if w > 0.0:
        bprime = rect(w, w, lx - w, ly - w)
        b_loop = geo.addCurveLoop(bprime)
        surf[labels.WALL_STRIP].append(geo.addPlaneSurface([outer_loop, b_loop]))
        fluid_loop = b_loop
    else:
        fluid_loop = outer_loop
    if spec.interface is not None:
        arcs = _add_interface(gmsh, spec.interface, unit)
        c_loop = geo.addCurveLoop(arcs)
        surf[labels.OUTER].append(geo.addPlaneSurface([fluid_loop, c_loop]))
        surf[labels.INNER].append(geo.addPlaneSurface([c_loop]))
    else:
        surf[labels.OUTER].append(geo.addPlaneSurface([fluid_loop]))
    geo.synchronize()

    h1 = spec.wall_cell_size / unit
    fields = _line_fields(
        gmsh,
        [("x", 0.0), ("-x", lx), ("y", 0.0), ("-y", ly)],
        h1,
        spec.wall_layer_thickness / unit,
        spec.growth,
        spec.bulk_size / unit,
    )
    if arcs:
        fields.append(_interface_field(gmsh, spec, arcs, unit))
    _background(gmsh, fields)
    curves = {
        labels.WALL_BOTTOM: [walls[0]],
        labels.WALL_RIGHT: [walls[1]],
        labels.WALL_TOP: [walls[2]],
        labels.WALL_LEFT: [walls[3]],
        labels.INTERFACE: arcs,
        labels.BPRIME_BOUNDARY: bprime,
    }
    return {"curves": curves, "surfaces": surf, "plan": None}


def _layer_intervals(
    plan: _LayerPlan, spec: MeshSpec, unit: float, length: float
) -> tuple[list[float], list[tuple[int, float]]]:
    """Return the breakpoints and per-interval (ncells, progression) along one axis."""
    depth = plan.depth
    offs = [0.0]
    for s in plan.segments:
        offs.append(offs[-1] + s.length)
    offs[-1] = depth
    if plan.bprime_index:
        offs[plan.bprime_index] = spec.wall_layer / unit  # B' exactly at w
    mid = length - 2.0 * depth
    nmid = max(1, math.ceil(mid / plan.tangential - 1e-9))
    xs = offs + [length - o for o in reversed(offs)]
    dist = [(s.ncells, s.ratio) for s in plan.segments]
    dist += [(nmid, 1.0)]
    dist += [(s.ncells, 1.0 / s.ratio) for s in reversed(plan.segments)]
    return xs, dist


def _block_lines(
    geo: Any, xs: list[float], ys: list[float]
) -> tuple[list[list[int]], list[list[int]]]:
    """Add the breakpoints' points and the lines ``hl[i][j]`` (along x), ``vl[i][j]`` (along y)."""
    nx, ny = len(xs) - 1, len(ys) - 1
    pts = [[geo.addPoint(xs[i], ys[j], 0.0) for j in range(ny + 1)] for i in range(nx + 1)]
    hl = [[geo.addLine(pts[i][j], pts[i + 1][j]) for j in range(ny + 1)] for i in range(nx)]
    vl = [[geo.addLine(pts[i][j], pts[i][j + 1]) for j in range(ny)] for i in range(nx + 1)]
    return hl, vl


def _add_blocks(
    gmsh: Any,
    spec: MeshSpec,
    unit: float,
    hl: list[list[int]],
    vl: list[list[int]],
    kb: int,
) -> tuple[dict[int, list[int]], list[int], list[int]]:
    """Add a plane surface per block; the central (unstructured) one holds the capsule.

    Returns the surfaces by region, the structured (transfinite) surfaces and the
    interface curves (empty without a capsule).
    """
    geo = gmsh.model.geo
    nx, ny = len(hl), len(vl[0])
    ic, jc = nx // 2, ny // 2  # the central (unstructured) interval
    surf: dict[int, list[int]] = {labels.INNER: [], labels.OUTER: [], labels.WALL_STRIP: []}
    transfinite: list[int] = []
    arcs: list[int] = []
    for i in range(nx):
        for j in range(ny):
            loop = geo.addCurveLoop([hl[i][j], vl[i + 1][j], -hl[i][j + 1], -vl[i][j]])
            in_strip = kb > 0 and (i < kb or i >= nx - kb or j < kb or j >= ny - kb)
            region = labels.WALL_STRIP if in_strip else labels.OUTER
            if (i, j) == (ic, jc) and spec.interface is not None:
                arcs = _add_interface(gmsh, spec.interface, unit)
                c_loop = geo.addCurveLoop(arcs)
                s = geo.addPlaneSurface([loop, c_loop])
                surf[labels.INNER].append(geo.addPlaneSurface([c_loop]))
            else:
                s = geo.addPlaneSurface([loop])
            surf[region].append(s)
            if (i, j) != (ic, jc):
                transfinite.append(s)
    return surf, transfinite, arcs


def _set_transfinite(
    mesh: Any,
    hl: list[list[int]],
    vl: list[list[int]],
    xdist: list[tuple[int, float]],
    ydist: list[tuple[int, float]],
    transfinite: list[int],
) -> None:
    """Impose the layer distributions on the block lines and structure the surfaces."""
    nx, ny = len(xdist), len(ydist)
    for i in range(nx):
        n, r = xdist[i]
        for j in range(ny + 1):
            mesh.setTransfiniteCurve(hl[i][j], n + 1, "Progression", r)
    for j in range(ny):
        n, r = ydist[j]
        for i in range(nx + 1):
            mesh.setTransfiniteCurve(vl[i][j], n + 1, "Progression", r)
    for s in transfinite:
        mesh.setTransfiniteSurface(s, "Alternate")


def _block_curves(
    hl: list[list[int]], vl: list[list[int]], kb: int, arcs: list[int]
) -> dict[int, list[int]]:
    """Label the walls, the interface and B' (the lines at breakpoint ``kb``)."""
    nx, ny = len(hl), len(vl[0])
    curves: dict[int, list[int]] = {
        labels.WALL_LEFT: [vl[0][j] for j in range(ny)],
        labels.WALL_RIGHT: [vl[nx][j] for j in range(ny)],
        labels.WALL_BOTTOM: [hl[i][0] for i in range(nx)],
        labels.WALL_TOP: [hl[i][ny] for i in range(nx)],
        labels.INTERFACE: arcs,
        labels.BPRIME_BOUNDARY: [],
    }
    if kb > 0:
        curves[labels.BPRIME_BOUNDARY] = (
            [hl[i][kb] for i in range(kb, nx - kb)]
            + [vl[nx - kb][j] for j in range(kb, ny - kb)]
            + [hl[i][ny - kb] for i in range(kb, nx - kb)]
            + [vl[kb][j] for j in range(kb, ny - kb)]
        )
    return curves


def _build_anisotropic(gmsh: Any, spec: MeshSpec, unit: float) -> dict[str, Any]:
    geo = gmsh.model.geo
    lx, ly = spec.Lx / unit, spec.Ly / unit
    plan = _choose_layer(spec, unit)
    ht = plan.tangential
    depth = plan.depth
    xs, xdist = _layer_intervals(plan, spec, unit, lx)
    ys, ydist = _layer_intervals(plan, spec, unit, ly)
    hl, vl = _block_lines(geo, xs, ys)
    kb = plan.bprime_index
    surf, transfinite, arcs = _add_blocks(gmsh, spec, unit, hl, vl, kb)
    geo.synchronize()
    _set_transfinite(gmsh.model.mesh, hl, vl, xdist, ydist, transfinite)

    fields: list[int] = []
    bulk = spec.bulk_size / unit
    if ht < bulk:
        fields += _line_fields(
            gmsh,
            [("x", depth), ("-x", lx - depth), ("y", depth), ("-y", ly - depth)],
            ht,
            0.0,
            spec.growth,
            bulk,
        )
    if arcs:
        fields.append(_interface_field(gmsh, spec, arcs, unit))
    _background(gmsh, fields)
    return {"curves": _block_curves(hl, vl, kb, arcs), "surfaces": surf, "plan": plan}


def _fix_entities_section(path: Path, bboxes: dict[tuple[int, int], tuple[float, ...]]) -> None:
    """Rewrite the ``$Entities`` coordinates of an ASCII MSH 4.1 file in metres.

    gmsh 4.8 applies ``Mesh.ScalingFactor`` to the nodes only: it writes point
    entities unscaled and scales curve/surface bounding boxes about their centres.
    ``bboxes`` maps ``(dim, tag)`` to the bounding box in metres.
    """
    text = path.read_text()
    start = text.find("$Entities\n")
    end = text.find("$EndEntities", start)
    if start < 0 or end < 0:
        return
    body = text[start + len("$Entities\n") : end].splitlines()
    counts = [int(v) for v in body[0].split()]
    out = [body[0]]
    row = 1
    for dim, count in enumerate(counts):
        ncoord = 3 if dim == 0 else 6
        for _ in range(count):
            tok = body[row].split()
            box = bboxes[(dim, int(tok[0]))]
            tok[1 : 1 + ncoord] = [repr(float(v)) for v in box[:ncoord]]
            out.append(" ".join(tok))
            row += 1
    out += body[row:]
    path.write_text(text[: start + len("$Entities\n")] + "\n".join(out) + "\n" + text[end:])


def _surface_cells(
    mesh: Any, built: dict[str, Any], lookup: np.ndarray, tri_type: int, ntri: int
) -> tuple[np.ndarray, dict[int, int]]:
    """Return the triangles' vertex indices (corners only) and the cell count per region."""
    cells_list = []
    region_cells: dict[int, int] = {}
    for tag, ents in built["surfaces"].items():
        count = 0
        for ent in ents:
            etypes, _, enodes = mesh.getElements(2, ent)
            for et, en in zip(etypes, enodes, strict=True):
                if et != tri_type:
                    raise RuntimeError(f"unexpected element type {et} in surface {ent}")
                conn = lookup[en.astype(np.int64)].reshape(-1, ntri)[:, :3]
                cells_list.append(conn)
                count += conn.shape[0]
        if ents:
            region_cells[tag] = count
    return np.concatenate(cells_list, axis=0), region_cells


def _check_conforming(cells: np.ndarray, pts: np.ndarray, spec: MeshSpec) -> np.ndarray:
    """Check that the boundary edges (used by one cell) make up the cavity walls.

    Returns the sorted vertex pairs of every cell's three edges (edge 01 of all cells,
    then 12, then 20).
    """
    pairs = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    _, inverse, counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    if counts.max() > 2:
        raise RuntimeError("non-manifold mesh: an edge is shared by more than 2 cells")
    once = counts[inverse.ravel()] == 1
    blen = np.hypot(*(pts[pairs[once, 1]] - pts[pairs[once, 0]]).T).sum()
    if abs(blen - 2.0 * (spec.Lx + spec.Ly)) > 1e-9 * (spec.Lx + spec.Ly):
        raise RuntimeError(
            "mesh is not conforming: its boundary is longer than the cavity walls "
            f"({blen:.6g} m vs {2.0 * (spec.Lx + spec.Ly):.6g} m)"
        )
    return pairs


def _interface_counts(
    mesh: Any,
    arcs: list[int],
    lookup: np.ndarray,
    order: int,
    pairs: np.ndarray,
    xy: np.ndarray,
    nv: int,
) -> tuple[int, int, float | None]:
    """Return the interface's vertices, edges and smallest adjacent cell (``None``: none)."""
    if not arcs:
        return 0, 0, None
    line_type = mesh.getElementType("line", order)
    nline = mesh.getElementProperties(line_type)[3]
    segs = []
    for ent in arcs:
        etypes, _, enodes = mesh.getElements(1, ent)
        for et, en in zip(etypes, enodes, strict=True):
            if et == line_type:
                segs.append(lookup[en.astype(np.int64)].reshape(-1, nline)[:, :2])
    iseg = np.sort(np.concatenate(segs, axis=0), axis=1)
    keys = iseg[:, 0] * nv + iseg[:, 1]
    ckeys = pairs[:, 0] * nv + pairs[:, 1]
    on_c = np.isin(ckeys, keys).reshape(3, -1).any(axis=0)
    diam = edge_lengths(xy).max(axis=1)
    return int(np.unique(iseg).size), int(iseg.shape[0]), float(diam[on_c].min())


def _collect_stats(
    gmsh: Any,
    spec: MeshSpec,
    unit: float,
    order: int,
    built: dict[str, Any],
) -> MeshStats:
    """Compute :class:`MeshStats` from gmsh's in-memory mesh (converted to metres)."""
    mesh = gmsh.model.mesh
    tags, coords, _ = mesh.getNodes()
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags.astype(np.int64)] = np.arange(tags.size)
    pts = coords.reshape(-1, 3)[:, :2] * unit
    tri_type = mesh.getElementType("triangle", order)
    ntri = mesh.getElementProperties(tri_type)[3]
    cells, region_cells = _surface_cells(mesh, built, lookup, tri_type, ntri)

    xy = gather_vertices(pts, cells)
    areas = signed_areas(xy)
    if np.any(areas <= 0.0):
        raise RuntimeError(
            f"gmsh produced {int(np.sum(areas <= 0.0))} inverted or degenerate cells"
        )
    edges = unique_edges(cells)
    elen = np.hypot(*(pts[edges[:, 1]] - pts[edges[:, 0]]).T)
    q = triangle_quality(xy)
    pairs = _check_conforming(cells, pts, spec)
    iv, ie, h_if = _interface_counts(
        mesh, built["curves"][labels.INTERFACE], lookup, order, pairs, xy, pts.shape[0]
    )

    plan: _LayerPlan | None = built["plan"]
    return MeshStats(
        ncells=int(cells.shape[0]),
        nvertices=int(np.unique(cells).size),
        nedges=int(edges.shape[0]),
        min_edge=float(elen.min()),
        max_edge=float(elen.max()),
        worst_quality=float(q.min()),
        min_interface_cell_size=h_if,
        region_cells=region_cells,
        interface_vertices=iv,
        interface_edges=ie,
        order=order,
        wall_layer_depth=None if plan is None else plan.depth * unit,
        wall_tangential_size=None if plan is None else plan.tangential * unit,
    )


def _generate_serial(spec: MeshSpec, path: Path, order: int) -> MeshStats:
    import gmsh

    t0 = time.perf_counter()
    unit = _model_unit(spec)
    gmsh.initialize(readConfigFiles=False)
    try:
        _set_options(gmsh, spec, unit)
        gmsh.model.add("pcaps")
        if spec.wall_grading == "anisotropic":
            built = _build_anisotropic(gmsh, spec, unit)
        else:
            built = _build_isotropic(gmsh, spec, unit)
        for tag, ents in built["curves"].items():
            _physical(gmsh, 1, ents, tag, labels.CURVE_NAMES[tag])
        for tag, ents in built["surfaces"].items():
            _physical(gmsh, 2, ents, tag, labels.SURFACE_NAMES[tag])
        gmsh.model.mesh.generate(2)
        if order > 1:
            gmsh.model.mesh.setOrder(order)
        stats = _collect_stats(gmsh, spec, unit, order, built)
        bboxes = {
            (d, t): tuple(v * unit for v in gmsh.model.getBoundingBox(d, t))
            for d, t in gmsh.model.getEntities()
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    _fix_entities_section(path, bboxes)
    stats.time_s = time.perf_counter() - t0
    return stats


def generate_msh(
    spec: MeshSpec,
    path: str | Path,
    order: int = 1,
    comm: Any = None,
) -> MeshStats:
    """Mesh the cavity of ``spec`` and write it as a gmsh MSH 4.1 ASCII file.

    Parameters
    ----------
    spec : MeshSpec
        Geometry and resolution.
    path : str or pathlib.Path
        Output file (``.msh``); parent folders are created. Coordinates are in
        metres; only physical entities (tags and names of
        :mod:`pcaps.mesh.labels`) are saved.
    order : int
        Geometry order of the triangles (1: straight; 2 or 3: gmsh places the
        high-order nodes, those of the membrane exactly on the ellipse).
    comm : mpi4py.MPI.Comm, optional
        With a communicator only rank 0 runs gmsh; the statistics (or the error) are
        broadcast to all ranks, and the file exists when the call returns.

    Returns
    -------
    MeshStats
        Counts, edge lengths, quality and DOF estimates of the mesh.

    Raises
    ------
    ValueError
        If the anisotropic wall layer cannot fit between the walls and the capsule.
    RuntimeError
        If gmsh produced an invalid (inverted or non-conforming) mesh.

    Notes
    -----
    gmsh keeps global state: this function initializes and finalizes it, so it
    must not be called while the caller has its own gmsh session open.
    """
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order!r}")
    target = Path(path)
    if comm is None or comm.Get_size() == 1:
        return _generate_serial(spec, target, int(order))
    error: BaseException | None = None
    payload: tuple[bool, Any] | None = None
    if comm.Get_rank() == 0:
        try:
            payload = (True, _generate_serial(spec, target, int(order)))
        except Exception as exc:  # broadcast, then re-raise on every rank
            error = exc
            payload = (False, f"{type(exc).__name__}: {exc}")
    ok, result = comm.bcast(payload, root=0)
    if not ok:
        if error is not None:
            raise error
        raise RuntimeError(f"mesh generation failed on rank 0: {result}")
    return result
