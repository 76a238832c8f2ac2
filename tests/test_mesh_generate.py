"""Tests of the gmsh cavity mesher (:mod:`pcaps.mesh.generate`) and of the quality measures.

The meshes are coarse (a 20 um cavity) so that each test takes well under a second;
they are read back with meshio and, once per variant, with PETSc's DMPlex.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import meshio
import numpy as np
import pytest

from pcaps.mesh import labels
from pcaps.mesh.generate import EllipseSpec, MeshSpec, MeshStats, generate_msh
from pcaps.mesh.quality import (
    edge_lengths,
    signed_areas,
    triangle_quality,
    unique_edges,
)

LX, LY = 20e-6, 18e-6
ELLIPSE = EllipseSpec(center=(9.0e-6, 9.5e-6), a1=3.0e-6, a2=2.0e-6, theta=0.3)
CIRCLE = EllipseSpec(center=(10.0e-6, 9.0e-6), a1=2.5e-6, a2=2.5e-6, theta=math.pi / 2)


def make_spec(**kw: Any) -> MeshSpec:
    """Return a coarse spec, with ``kw`` overriding fields."""
    base: dict[str, Any] = dict(
        Lx=LX,
        Ly=LY,
        interface=ELLIPSE,
        wall_layer=0.6e-6,
        interface_size=0.5e-6,
        interface_layer=0.5e-6,
        interface_layer_cells=1,
        wall_layer_thickness=0.4e-6,
        wall_layer_cells=2,
        wall_grading="anisotropic",
        growth=1.3,
        bulk_size=2.0e-6,
    )
    base.update(kw)
    return MeshSpec(**base)


class ReadBack:
    """A generated mesh read back with meshio: corner cells and curves per tag."""

    def __init__(self, path: Path) -> None:
        m = meshio.read(str(path))
        self.points = m.points[:, :2]
        self.field_data = m.field_data
        self.cells: dict[int, np.ndarray] = {}
        self.cells_full: dict[int, list[np.ndarray]] = {}
        self.lines: dict[int, np.ndarray] = {}
        self.lines_full: dict[int, list[np.ndarray]] = {}
        for block, phys in zip(m.cells, m.cell_data["gmsh:physical"], strict=True):
            tag = int(phys[0])
            assert np.all(phys == tag)
            if block.type.startswith("triangle"):
                self.cells_full.setdefault(tag, []).append(block.data)
            elif block.type.startswith("line"):
                self.lines_full.setdefault(tag, []).append(block.data)
            else:
                raise AssertionError(f"unexpected cell type {block.type}")
        for tag, blocks in self.cells_full.items():
            self.cells[tag] = np.concatenate([b[:, :3] for b in blocks])
        for tag, blocks in self.lines_full.items():
            self.lines[tag] = np.concatenate([b[:, :2] for b in blocks])

    def all_cells(self) -> np.ndarray:
        return np.concatenate(list(self.cells.values()))

    def xy(self, tag: int | None = None) -> np.ndarray:
        cells = self.all_cells() if tag is None else self.cells[tag]
        return self.points[cells]

    def curve_nodes(self, tag: int) -> np.ndarray:
        """Every node (high-order ones included) of the line elements of ``tag``."""
        idx = np.unique(np.concatenate([b.ravel() for b in self.lines_full[tag]]))
        return self.points[idx]

    def curve_length(self, tag: int) -> float:
        seg = self.points[self.lines[tag]]
        return float(np.hypot(*(seg[:, 1] - seg[:, 0]).T).sum())


def build(tmp_path: Path, name: str = "m.msh", order: int = 1, **kw: Any):
    spec = make_spec(**kw)
    path = tmp_path / name
    stats = generate_msh(spec, path, order=order)
    return spec, stats, ReadBack(path)


# ---------------------------------------------------------------- quality.py


def test_quality_measures_on_known_triangles() -> None:
    h = math.sqrt(3.0) / 2.0
    tris = np.array(
        [
            [[0.0, 0.0], [1.0, 0.0], [0.5, h]],  # equilateral, CCW
            [[0.0, 0.0], [0.5, h], [1.0, 0.0]],  # equilateral, CW (inverted)
            [[0.0, 0.0], [4.0, 0.0], [0.0, 0.1]],  # thin right triangle
            [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],  # degenerate
        ]
    )
    a = signed_areas(tris)
    np.testing.assert_allclose(a, [h / 2, -h / 2, 0.2, 0.0], atol=1e-15)
    np.testing.assert_allclose(edge_lengths(tris)[0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(edge_lengths(tris)[2], [4.0, math.hypot(4, 0.1), 0.1])
    q = triangle_quality(tris)
    np.testing.assert_allclose(q[:2], [1.0, -1.0])
    np.testing.assert_allclose(q[2], math.sqrt(3) * 0.4 / (16 + 0.01))
    assert q[3] == 0.0
    # invariant under scaling, rotation, translation
    c, s = math.cos(0.7), math.sin(0.7)
    rot = np.array([[c, -s], [s, c]])
    moved = 1e-6 * tris @ rot.T + np.array([3e-6, -1e-6])
    np.testing.assert_allclose(triangle_quality(moved), q, atol=1e-12)
    # a trailing z coordinate is ignored
    xyz = np.concatenate([tris, np.zeros((4, 3, 1))], axis=2)
    np.testing.assert_allclose(triangle_quality(xyz), q)
    with pytest.raises(ValueError):
        triangle_quality(np.zeros((3, 4, 2)))


def test_unique_edges() -> None:
    cells = np.array([[0, 1, 2], [2, 1, 3]])
    np.testing.assert_array_equal(unique_edges(cells), [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])


# ---------------------------------------------------------------- specs


def test_spec_validation() -> None:
    with pytest.raises(ValueError, match="a1 >= a2"):
        EllipseSpec((0.0, 0.0), 1.0, 2.0)
    with pytest.raises(ValueError, match="wall_grading"):
        make_spec(wall_grading="quads")
    with pytest.raises(ValueError, match="growth"):
        make_spec(growth=1.0)
    with pytest.raises(ValueError, match="inside"):
        make_spec(interface=EllipseSpec((2.0e-6, 9.0e-6), 1.5e-6, 1.0e-6))
    with pytest.raises(ValueError, match="wall_layer_cells"):
        make_spec(wall_layer_cells=0)


def test_ellipse_helpers() -> None:
    e = EllipseSpec((1.0, 2.0), 3.0, 1.0, theta=math.pi / 2)
    ex, ey = e.half_extents()
    assert ex == pytest.approx(1.0) and ey == pytest.approx(3.0)
    on_curve = np.array([[1.0, 5.0], [2.0, 2.0]])
    np.testing.assert_allclose(e.implicit(on_curve), [0.0, 0.0], atol=1e-15)
    assert EllipseSpec((0, 0), 2.0, 2.0).perimeter == pytest.approx(4 * math.pi)


class _Scene:
    """Stand-in for pcaps.scene objects: dotted keys plus ``derived``."""

    def __init__(self, values: dict[str, Any], derived: dict[str, float]) -> None:
        self._values = values
        self.derived = derived

    def __getitem__(self, key: str) -> Any:
        return self._values[key]


def _scene(kind: str = "elastic") -> _Scene:
    return _Scene(
        {
            "capsule.kind": kind,
            "capsule.center_m": [50e-6, 40e-6],
            "capsule.orientation_rad": 0.25,
            "domain.wall_layer_m": 0.6e-6,
            "mesh.interface_size_m": 0.3e-6,
            "mesh.interface_layer_m": 0.474e-6,
            "mesh.interface_layer_cells": 2,
            "mesh.wall_layer_thickness_m": 0.39e-6,
            "mesh.wall_layer_cells": 4,
            "mesh.wall_grading": "isotropic",
            "mesh.growth": 1.2,
            "mesh.bulk_size_m": 4e-6,
        },
        {"Lx_m": 100e-6, "Ly_m": 90e-6, "a1_m": 4e-6, "a2_m": 2.5e-6},
    )


def test_from_scene() -> None:
    spec = MeshSpec.from_scene(_scene())
    assert spec.Lx == 100e-6 and spec.Ly == 90e-6
    assert spec.interface == EllipseSpec((50e-6, 40e-6), 4e-6, 2.5e-6, 0.25)
    assert spec.wall_layer == 0.6e-6 and spec.interface_layer_cells == 2
    assert spec.wall_grading == "isotropic" and spec.growth == 1.2
    assert spec.interface_cell_size == pytest.approx(0.237e-6)
    assert spec.wall_cell_size == pytest.approx(0.0975e-6)
    assert MeshSpec.from_scene(_scene("none")).interface is None


# ---------------------------------------------------------------- generated meshes

EXPECTED_GROUPS = {
    **{name: (tag, 1) for tag, name in labels.CURVE_NAMES.items()},
    **{name: (tag, 2) for tag, name in labels.SURFACE_NAMES.items()},
}


@pytest.mark.parametrize("grading", ["anisotropic", "isotropic"])
def test_groups_areas_orientation(tmp_path: Path, grading: str) -> None:
    spec, stats, m = build(tmp_path, wall_grading=grading)
    got = {name: (int(v[0]), int(v[1])) for name, v in m.field_data.items()}
    assert got == EXPECTED_GROUPS
    assert set(m.cells) == {labels.INNER, labels.OUTER, labels.WALL_STRIP}
    assert set(m.lines) == set(labels.CURVE_NAMES)
    # metres, no stray nodes
    assert m.points[:, 0].max() == pytest.approx(LX, rel=1e-14)
    assert m.points[:, 1].max() == pytest.approx(LY, rel=1e-14)
    assert np.unique(m.all_cells()).size == m.points.shape[0]

    xy = m.xy()
    areas = signed_areas(xy)
    assert np.all(areas > 0.0), "all cells must be counter-clockwise"
    assert areas.sum() == pytest.approx(LX * LY, rel=1e-12)
    # INNER is the membrane polygon: its area is pi a1 a2 up to the polygon error
    n = m.lines[labels.INTERFACE].shape[0]
    inner = signed_areas(m.xy(labels.INNER)).sum()
    exact = ELLIPSE.area
    assert inner < exact
    assert (exact - inner) / exact < 1.2 * (2.0 * math.pi**2 / 3.0) / n**2 * 3.0
    # stats agree with what was written
    assert stats.ncells == xy.shape[0]
    assert stats.nvertices == m.points.shape[0]
    assert stats.region_cells == {t: c.shape[0] for t, c in m.cells.items()}
    assert stats.interface_edges == n == stats.interface_vertices
    # Euler characteristic of the (simply connected) cavity: V - E + C = 1
    assert stats.nvertices - stats.nedges + stats.ncells == 1


def test_anisotropic_quality_bound(tmp_path: Path) -> None:
    """Structured wall cells are right triangles with legs (h1, <= h_t).

    Their shape measure is ``sqrt(3) / (rho + 1/rho)`` with ``rho <= h_t / h1``, so
    the bound for the whole mesh is that value at ``rho = h_t / h1`` (1 % slack for
    gmsh's node placement); the unstructured centre must reach 0.3.
    """
    spec, stats, m = build(tmp_path)
    rho = stats.wall_tangential_size / spec.wall_cell_size
    bound = 0.99 * math.sqrt(3.0) / (rho + 1.0 / rho)
    q = triangle_quality(m.xy())
    assert q.min() >= bound
    assert stats.worst_quality == pytest.approx(q.min(), rel=1e-9)
    t = stats.wall_layer_depth
    cen = m.xy().mean(axis=1)
    inside = (cen[:, 0] > t) & (cen[:, 0] < LX - t) & (cen[:, 1] > t) & (cen[:, 1] < LY - t)
    assert inside.sum() > 100
    assert q[inside].min() > 0.3


def test_isotropic_quality(tmp_path: Path) -> None:
    _, stats, m = build(tmp_path, wall_grading="isotropic")
    assert triangle_quality(m.xy()).min() > 0.3
    assert stats.wall_layer_depth is None


@pytest.mark.parametrize("order", [1, 3])
@pytest.mark.parametrize("interface", [ELLIPSE, CIRCLE], ids=["ellipse", "circle"])
def test_interface_nodes_on_exact_curve(tmp_path: Path, order: int, interface: EllipseSpec) -> None:
    _, stats, m = build(tmp_path, order=order, interface=interface)
    nodes = m.curve_nodes(labels.INTERFACE)
    n = m.lines[labels.INTERFACE].shape[0]
    assert nodes.shape[0] == order * n  # a closed curve of n order-k segments
    assert np.abs(interface.implicit(nodes)).max() < 1e-12
    assert stats.order == order
    # interface edges have about the interface cell size
    seg = m.points[m.lines[labels.INTERFACE]]
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T)
    h0 = make_spec().interface_cell_size
    assert 0.6 * h0 < length.min() and length.max() < 1.4 * h0


@pytest.mark.parametrize(
    ("grading", "wall_layer", "interface"),
    [
        ("anisotropic", 0.6e-6, ELLIPSE),
        ("isotropic", 0.6e-6, ELLIPSE),
        ("anisotropic", 5e-6, None),  # strip wider than the graded layer
        ("anisotropic", 0.1e-6, ELLIPSE),  # strip thinner than the first cell
    ],
)
def test_walls_and_bprime(
    tmp_path: Path, grading: str, wall_layer: float, interface: EllipseSpec | None
) -> None:
    spec, _, m = build(tmp_path, wall_grading=grading, wall_layer=wall_layer, interface=interface)
    p = m.points
    w = spec.wall_layer
    tol = 1e-12 * LX
    on = {
        labels.WALL_LEFT: (0, 0.0),
        labels.WALL_RIGHT: (0, LX),
        labels.WALL_BOTTOM: (1, 0.0),
        labels.WALL_TOP: (1, LY),
    }
    for tag, (axis, value) in on.items():
        nodes = m.curve_nodes(tag)
        assert np.abs(nodes[:, axis] - value).max() <= tol
        assert m.curve_length(tag) == pytest.approx(LY if axis == 0 else LX, rel=1e-12)
    # every B' node is on one of the four lines x = w, x = Lx - w, y = w, y = Ly - w
    b = m.curve_nodes(labels.BPRIME_BOUNDARY)
    d = np.min(
        np.abs(np.stack([b[:, 0] - w, b[:, 0] - (LX - w), b[:, 1] - w, b[:, 1] - (LY - w)])),
        axis=0,
    )
    assert d.max() <= tol
    assert np.all((b >= w - tol) & (b <= np.array([LX, LY]) - w + tol))
    assert m.curve_length(labels.BPRIME_BOUNDARY) == pytest.approx(
        2 * (LX - 2 * w) + 2 * (LY - 2 * w), rel=1e-12
    )
    # the regions are on the right side of B'
    cen = {t: m.xy(t).mean(axis=1) for t in m.cells}
    inside = {
        t: (c[:, 0] > w) & (c[:, 0] < LX - w) & (c[:, 1] > w) & (c[:, 1] < LY - w)
        for t, c in cen.items()
    }
    assert inside[labels.OUTER].all()
    assert labels.INNER not in m.cells or inside[labels.INNER].all()
    assert not inside[labels.WALL_STRIP].any()
    assert signed_areas(m.xy(labels.WALL_STRIP)).sum() == pytest.approx(
        LX * LY - (LX - 2 * w) * (LY - 2 * w), rel=1e-12
    )
    # first cells at the walls: wall_layer_thickness / wall_layer_cells within 1.5x
    # (or the strip width, when the strip is thinner than that)
    h1 = min(spec.wall_cell_size, w)
    cells = m.all_cells()
    edges = unique_edges(cells)
    length = np.hypot(*(p[edges[:, 1]] - p[edges[:, 0]]).T)

    def on_wall(q: np.ndarray) -> np.ndarray:
        return (
            (np.abs(q[:, 0]) <= tol)
            | (np.abs(q[:, 0] - LX) <= tol)
            | (np.abs(q[:, 1]) <= tol)
            | (np.abs(q[:, 1] - LY) <= tol)
        )

    near = on_wall(p[edges[:, 0]]) | on_wall(p[edges[:, 1]])
    assert h1 / 1.5 <= length[near].min() <= 1.5 * h1
    assert length.min() >= h1 / 1.5


def test_conforming_edges(tmp_path: Path) -> None:
    """Every interior edge has two cells; the edges with one cell are the walls."""
    _, _, m = build(tmp_path)
    cells = m.all_cells()
    pairs = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(pairs, axis=0, return_counts=True)
    assert counts.max() == 2
    bnd = m.points[uniq[counts == 1]]
    assert np.hypot(*(bnd[:, 1] - bnd[:, 0]).T).sum() == pytest.approx(2 * (LX + LY), rel=1e-12)
    # interface and B' edges are mesh edges shared by two cells
    for tag in (labels.INTERFACE, labels.BPRIME_BOUNDARY):
        lines = np.sort(m.lines[tag], axis=1)
        idx = np.searchsorted(
            uniq[:, 0] * len(m.points) + uniq[:, 1], lines[:, 0] * len(m.points) + lines[:, 1]
        )
        assert np.all(counts[idx] == 2)


@pytest.mark.parametrize("grading", ["anisotropic", "isotropic"])
def test_no_capsule_no_strip(tmp_path: Path, grading: str) -> None:
    _, stats, m = build(tmp_path, interface=None, wall_layer=0.0, wall_grading=grading)
    assert set(m.cells) == {labels.OUTER}
    assert set(m.lines) == set(labels.WALLS)
    assert set(m.field_data) == {labels.CURVE_NAMES[t] for t in labels.WALLS} | {"outer"}
    assert signed_areas(m.xy()).sum() == pytest.approx(LX * LY, rel=1e-12)
    assert stats.min_interface_cell_size is None
    assert stats.interface_dof_counts(3) == 0
    assert stats.discontinuous_dof_counts(2) == stats.dof_counts(2)


def test_capsule_without_strip_and_strip_without_capsule(tmp_path: Path) -> None:
    _, _, m = build(tmp_path, "a.msh", wall_layer=0.0)
    assert set(m.cells) == {labels.INNER, labels.OUTER}
    assert labels.BPRIME_BOUNDARY not in m.lines
    _, _, m = build(tmp_path, "b.msh", interface=None)
    assert set(m.cells) == {labels.OUTER, labels.WALL_STRIP}
    assert labels.INTERFACE not in m.lines


def test_capsule_near_wall_shrinks_layer(tmp_path: Path) -> None:
    near = EllipseSpec(center=(5.0e-6, 9.0e-6), a1=2.0e-6, a2=1.5e-6, theta=0.0)
    spec, stats, m = build(tmp_path, interface=near)
    assert stats.wall_tangential_size < spec.bulk_size
    assert signed_areas(m.xy()).min() > 0.0
    assert signed_areas(m.xy()).sum() == pytest.approx(LX * LY, rel=1e-12)
    assert np.abs(near.implicit(m.curve_nodes(labels.INTERFACE))).max() < 1e-12


def test_dof_counts_and_table() -> None:
    s = MeshStats(
        ncells=10,
        nvertices=9,
        nedges=18,
        min_edge=1e-7,
        max_edge=1e-6,
        worst_quality=0.5,
        min_interface_cell_size=2e-7,
        region_cells={11: 4, 12: 6},
        interface_vertices=4,
        interface_edges=4,
    )
    assert s.dof_counts(1) == 9
    assert s.dof_counts(2) == 9 + 18
    assert s.dof_counts(3, 2) == 2 * (9 + 2 * 18 + 10)
    assert s.discontinuous_dof_counts(2) == 27 + 8
    assert s.interface_dof_counts(3) == 12
    with pytest.raises(ValueError):
        s.dof_counts(0)
    table = s.format_table()
    for text in ("P3 vector", "P2 discontinuous", "P3 on interface curve", "inner (11)"):
        assert text in table


def test_default_like_spec_is_small_and_fast(tmp_path: Path) -> None:
    """The default cavity with the anisotropic layer stays in the low ten thousands."""
    spec = MeshSpec(
        Lx=100e-6,
        Ly=100e-6,
        interface=EllipseSpec((50e-6, 50e-6), 3.1e-6, 3.1e-6, math.pi / 2),
        wall_layer=0.6e-6,
        interface_size=2 * math.pi * 3.1e-6 / 64,
        interface_layer=0.474e-6,
        interface_layer_cells=2,
        wall_layer_thickness=0.39e-6,
        wall_layer_cells=4,
        wall_grading="anisotropic",
        growth=1.25,
        bulk_size=4e-6,
    )
    stats = generate_msh(spec, tmp_path / "default.msh")
    assert 2000 < stats.ncells < 30000
    assert stats.min_edge == pytest.approx(spec.wall_cell_size, rel=1e-6)
    assert stats.wall_tangential_size == pytest.approx(spec.bulk_size)


class _FakeComm:
    """One rank of a two-rank communicator; rank 1 receives ``incoming``."""

    def __init__(self, rank: int = 0, incoming: Any = None) -> None:
        self.rank = rank
        self.incoming = incoming
        self.sent: list[Any] = []

    def Get_size(self) -> int:  # noqa: N802 (mpi4py spelling)
        return 2

    def Get_rank(self) -> int:  # noqa: N802
        return self.rank

    def bcast(self, obj: Any, root: int = 0) -> Any:
        self.sent.append(obj)
        return obj if self.rank == root else self.incoming


def test_comm_broadcasts_stats(tmp_path: Path) -> None:
    comm = _FakeComm()
    stats = generate_msh(make_spec(interface=None), tmp_path / "c.msh", comm=comm)
    assert comm.sent == [(True, stats)]
    with pytest.raises(ValueError):
        generate_msh(make_spec(interface=None), tmp_path / "c.msh", order=0, comm=comm)
    # other ranks get the statistics without running gmsh
    other = _FakeComm(rank=1, incoming=(True, stats))
    assert generate_msh(make_spec(), tmp_path / "unused.msh", comm=other) is stats
    assert not (tmp_path / "unused.msh").exists()


def test_comm_broadcasts_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import pcaps.mesh.generate as gen

    def fail(*args: Any) -> MeshStats:
        raise RuntimeError("gmsh exploded")

    monkeypatch.setattr(gen, "_generate_serial", fail)
    root = _FakeComm()
    with pytest.raises(RuntimeError, match="gmsh exploded"):
        generate_msh(make_spec(), tmp_path / "x.msh", comm=root)
    assert root.sent == [(False, "RuntimeError: gmsh exploded")]
    other = _FakeComm(rank=1, incoming=root.sent[0])
    with pytest.raises(RuntimeError, match="rank 0: RuntimeError: gmsh exploded"):
        generate_msh(make_spec(), tmp_path / "x.msh", comm=other)


def test_entities_section_in_metres(tmp_path: Path) -> None:
    path = tmp_path / "e.msh"
    generate_msh(make_spec(), path)
    text = path.read_text()
    assert "$MeshFormat\n4.1 0 8\n" in text
    body = text[text.index("$Entities\n") + 10 : text.index("$EndEntities")].splitlines()
    npoints = int(body[0].split()[0])
    coords = np.array([[float(v) for v in line.split()[1:4]] for line in body[1 : 1 + npoints]])
    assert coords[:, 0].max() <= LX * (1 + 1e-12) and coords[:, 1].max() <= LY * (1 + 1e-12)
    assert coords[:, :2].min() >= 0.0


@pytest.mark.parametrize(
    ("grading", "order"), [("anisotropic", 1), ("isotropic", 1), ("anisotropic", 3)]
)
def test_petsc_reads_mesh(tmp_path: Path, grading: str, order: int) -> None:
    PETSc = pytest.importorskip("petsc4py.PETSc")
    path = tmp_path / "p.msh"
    stats = generate_msh(make_spec(wall_grading=grading), path, order=order)
    dm = PETSc.DMPlex().createFromFile(str(path), comm=PETSc.COMM_SELF)
    assert dm.getDimension() == 2
    c0, c1 = dm.getHeightStratum(0)
    v0, v1 = dm.getDepthStratum(0)
    assert c1 - c0 == stats.ncells and v1 - v0 == stats.nvertices

    def values(name: str) -> set[int]:
        return {int(v) for v in dm.getLabel(name).getValueIS().getIndices()}

    assert values("Face Sets") == {1, 2, 3, 4, 5, 6}
    assert values("Cell Sets") == {11, 12, 13}
    cell_sets = dm.getLabel("Cell Sets")
    for tag, count in stats.region_cells.items():
        assert cell_sets.getStratumSize(tag) == count
    assert dm.getLabel("Face Sets").getStratumSize(labels.INTERFACE) == stats.interface_edges


def test_scene_stub_generates(tmp_path: Path) -> None:
    """A spec read from a (coarsened) scene stand-in produces a mesh."""
    sc = _scene()
    sc._values.update(
        {
            "mesh.bulk_size_m": 8e-6,
            "mesh.wall_layer_thickness_m": 1.2e-6,
            "mesh.wall_layer_cells": 2,
            "mesh.interface_size_m": 1e-6,
            "mesh.interface_layer_m": 1e-6,
            "mesh.interface_layer_cells": 1,
        }
    )
    stats = generate_msh(MeshSpec.from_scene(sc), tmp_path / "s.msh")
    assert set(stats.region_cells) == {labels.INNER, labels.OUTER, labels.WALL_STRIP}
