"""Tests of pcaps.io and pcaps.plot: Lagrange output files, run directory, figures.

Serial: ``PYTHONPATH=src python -m pytest tests/test_io.py``.
Parallel: ``mpirun -n 2 python -m pytest -m mpi --with-mpi tests/test_io.py``.
"""

import json
import shutil
import tempfile
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
from mpi4py import MPI

from pcaps import io
from pcaps.plot import plot_field, plot_mesh

L = 20e-6  # side of the test square (m)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------
# A small curved set-up
# --------------------------------------------------------------------------
def straight_cells(k, n=3):
    """Lagrange nodes (ncells, nn, 2) of a structured n x n triangulation of [0,1]^2."""
    ij = np.array([(i, j) for j in range(n) for i in range(n)], dtype=float)
    p00, p10, p01, p11 = ij, ij + (1, 0), ij + (0, 1), ij + (1, 1)
    tri = np.concatenate(
        [np.stack([p00, p10, p11], axis=1), np.stack([p00, p11, p01], axis=1)]
    ) / n  # (ncells, 3, 2), counter-clockwise
    lat = io.lagrange_lattice(k)
    return (
        tri[:, None, 0, :]
        + lat[None, :, 0:1] * (tri[:, None, 1, :] - tri[:, None, 0, :])
        + lat[None, :, 1:2] * (tri[:, None, 2, :] - tri[:, None, 0, :])
    )


def curved_cells(k, n=3):
    """Nodes mapped through a smooth nonlinear map of the square, scaled to L (m)."""
    x = straight_cells(k, n)
    s, t = x[..., 0], x[..., 1]
    fx = s + 0.06 * np.sin(np.pi * s) * np.sin(np.pi * t)
    fy = t + 0.05 * s * t * (1.0 - t) + 0.03 * s**2
    return L * np.stack([fx, fy], axis=-1)


def poly(k, x, shift=0.0):
    """Evaluate a polynomial of total degree k in the scaled coordinates x / L."""
    s, t = x[..., 0] / L, x[..., 1] / L
    out = np.full(s.shape, 1.0 + shift)
    for i in range(k + 1):
        for j in range(k + 1 - i):
            if i + j:
                out = out + (1.0 + i + 2.0 * j) * s**i * t**j
    return out


def setup_fields(k):
    x = curved_cells(k)
    fields = {"p": poly(k, x), "u": np.stack([poly(k, x, 1.0), -poly(k, x, 2.0)], axis=-1)}
    region = np.where(x[:, :3, 0].mean(axis=1) < 0.5 * L, 11, 12).astype(np.int32)
    return x, fields, region


def signed_areas(points, tris):
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    ab, ac = b - a, c - a
    return 0.5 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])


def assert_close(actual, expected):
    """Agreement to 1e-14 (relative, or absolute near zero)."""
    np.testing.assert_allclose(actual, expected, rtol=1e-14, atol=1e-14)


# --------------------------------------------------------------------------
# Reference element and sub-triangulation
# --------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3])
def test_lattice_ordering(k):
    lat = io.lagrange_lattice(k)
    assert lat.shape == ((k + 1) * (k + 2) // 2, 2)
    np.testing.assert_array_equal(lat[:3], [[0, 0], [1, 0], [0, 1]])
    verts = lat[:3]
    for e, (a, b) in enumerate([(0, 1), (1, 2), (2, 0)]):
        nodes = lat[3 + e * (k - 1) : 3 + (e + 1) * (k - 1)]
        expected = [verts[a] + j / k * (verts[b] - verts[a]) for j in range(1, k)]
        np.testing.assert_allclose(nodes.reshape(-1, 2), np.reshape(expected, (-1, 2)), atol=1e-15)
    if k == 3:
        np.testing.assert_allclose(lat[9], [1 / 3, 1 / 3], atol=1e-15)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_subtriangulation_reference(k):
    sub = io.subtriangulation(k)
    lat = io.lagrange_lattice(k)
    assert sub.shape == (k * k, 3)
    assert set(sub.ravel().tolist()) == set(range(len(lat)))
    np.testing.assert_allclose(signed_areas(lat, sub), 0.5 / k**2, rtol=1e-13)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_subtriangles_cover_straight_cells_and_are_ccw(k):
    x = straight_cells(k) * L
    cell_area = signed_areas(x.reshape(-1, 2), np.arange(len(x))[:, None] * x.shape[1] + [0, 1, 2])
    sub = io.subtriangulation(k)
    pts = x.reshape(-1, 2)
    tris = (np.arange(len(x))[:, None, None] * x.shape[1] + sub[None]).reshape(-1, 3)
    a = signed_areas(pts, tris).reshape(len(x), k * k)
    assert np.all(a > 0)
    np.testing.assert_allclose(a.sum(axis=1), cell_area, rtol=1e-13)
    np.testing.assert_allclose(a, np.repeat(cell_area[:, None], k * k, axis=1) / k**2, rtol=1e-12)
    np.testing.assert_allclose(cell_area.sum(), L**2, rtol=1e-13)
    # curved cells: still all counter-clockwise
    xc = curved_cells(k)
    assert np.all(signed_areas(xc.reshape(-1, 2), tris) > 0)


#: VTK's node order of the Lagrange triangle (VTK_LAGRANGE_TRIANGLE, vtkLagrangeTriangle;
#: for k = 2 that of VTK_QUADRATIC_TRIANGLE, for k = 3 also gmsh's triangle10), written
#: out from VTK's documentation, not computed: the vertices, then each edge (0-1, 1-2,
#: 2-0) walked from its first vertex, then the centre
VTK_PCOORDS = {
    1: [(0, 0), (1, 0), (0, 1)],
    2: [(0, 0), (1, 0), (0, 1), (1 / 2, 0), (1 / 2, 1 / 2), (0, 1 / 2)],
    3: [(0, 0), (1, 0), (0, 1), (1 / 3, 0), (2 / 3, 0), (2 / 3, 1 / 3), (1 / 3, 2 / 3),
        (0, 2 / 3), (0, 1 / 3), (1 / 3, 1 / 3)],
}


@pytest.mark.parametrize("k", [1, 2, 3])
def test_vtk_ordering_is_ours(k, tmp_path):
    """A real reader (meshio) of our .vtu finds VTK's node order and the field at its points.

    Straight cells: node ``i`` of a VTK Lagrange triangle lies at ``x0 + r (x1 - x0) +
    s (x2 - x0)`` with ``(r, s)`` VTK's parametric coordinates of node ``i``; the field
    read at each point is the polynomial at that point, and the XDMF view (read by meshio
    too) carries the same value at the same point.
    """
    nn = (k + 1) * (k + 2) // 2
    np.testing.assert_array_equal(io.vtk_lagrange_triangle_permutation(k), np.arange(nn))
    np.testing.assert_allclose(io._vtk_lagrange_triangle_pcoords(k), VTK_PCOORDS[k],
                               atol=1e-15)
    x = straight_cells(k) * L
    fields = {"p": poly(k, x)}
    io.write_vtu(tmp_path / "f.vtu", k, x, fields)
    io.write_fields(tmp_path, None, k, x, fields)
    mesh = meshio.read(tmp_path / "f.vtu")
    assert [c.type for c in mesh.cells] == ["VTK_LAGRANGE_TRIANGLE"]
    conn = mesh.cells[0].data
    assert conn.shape == (len(x), nn)
    pts = mesh.points[:, :2][conn]                      # (cells, nodes, 2) in VTK order
    rs = np.asarray(VTK_PCOORDS[k], float)
    expected = (pts[:, None, 0] + rs[None, :, 0:1] * (pts[:, None, 1] - pts[:, None, 0])
                + rs[None, :, 1:2] * (pts[:, None, 2] - pts[:, None, 0]))
    np.testing.assert_allclose(pts, expected, rtol=0, atol=1e-15 * L)
    assert_close(mesh.point_data["p"][conn], poly(k, pts))
    # the XDMF's (linear sub-triangle) points are the same Lagrange points, same values
    view = meshio.read(tmp_path / "fields.xdmf")
    np.testing.assert_array_equal(view.points[:, :2], mesh.points[:, :2])
    np.testing.assert_array_equal(view.point_data["p"], mesh.point_data["p"])


def test_degree_out_of_range():
    for k in (0, 4, 2.5, True):
        with pytest.raises(ValueError, match="degree"):
            io.lagrange_lattice(k)


# --------------------------------------------------------------------------
# HDF5 / XDMF
# --------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3])
def test_write_read_fields(k, tmp_path):
    x, fields, region = setup_fields(k)
    io.write_fields(tmp_path / "out", None, k, x, fields, cell_region=region)
    nn, ns = x.shape[1], k * k

    back = io.read_fields(tmp_path / "out" / "fields.h5")
    assert back["k"] == k and back["time"] is None and back["times"] == []
    np.testing.assert_array_equal(back["cell_nodes"], x)
    np.testing.assert_array_equal(back["cell_region"], region)
    assert sorted(back["fields"]) == ["p", "u"]
    assert_close(back["fields"]["p"], poly(k, back["cell_nodes"]))
    np.testing.assert_array_equal(back["fields"]["u"], fields["u"])
    pts = back["points"]
    assert pts.shape == (len(x) * nn, 2) and back["triangles"].shape == (len(x) * ns, 3)
    assert_close(back["point_fields"]["p"], poly(k, pts))
    assert_close(back["point_fields"]["u"][:, 1], -poly(k, pts, 2.0))
    assert np.all(signed_areas(pts, back["triangles"]) > 0)

    # the ParaView view, through meshio's XDMF 3 reader
    mesh = meshio.read(tmp_path / "out" / "fields.xdmf")
    np.testing.assert_array_equal(mesh.points, pts)
    assert [c.type for c in mesh.cells] == ["triangle"]
    np.testing.assert_array_equal(mesh.cells[0].data, back["triangles"])
    assert_close(mesh.point_data["p"], poly(k, mesh.points))
    u3 = mesh.point_data["u"]
    assert u3.shape == (len(pts), 3)
    assert_close(u3[:, 0], poly(k, mesh.points, 1.0))
    np.testing.assert_array_equal(u3[:, 2], 0.0)
    np.testing.assert_array_equal(mesh.cell_data["cell_region"][0], np.repeat(region, ns))

    with h5py.File(tmp_path / "out" / "fields.h5", "r") as f:
        assert f["mesh/triangles"].dtype == np.int64 and f["mesh/points"].dtype == np.float64
        assert f["fields/u"].shape == (len(pts), 2)
        assert f.attrs["layout"] == "snapshot"
        assert int(f["lagrange"].attrs["degree"]) == k


def test_discontinuous_field_kept_per_cell(tmp_path):
    x = curved_cells(2)
    jump = np.where(np.arange(len(x)) % 2 == 0, 1.0, -1.0)[:, None] * np.ones(x.shape[:2])
    io.write_fields(tmp_path, None, 2, x, {"q": jump})
    back = io.read_fields(tmp_path)
    np.testing.assert_array_equal(back["fields"]["q"], jump)
    # cells 0 and 9 share the diagonal of square 0: the same point carries +1 and -1
    nn = x.shape[1]
    pts, q = back["points"], back["point_fields"]["q"]
    np.testing.assert_array_equal(pts[0], pts[9 * nn])
    assert (q[0], q[9 * nn]) == (1.0, -1.0)


def test_time_series(tmp_path):
    k = 2
    x, fields, _ = setup_fields(k)
    for t in (0.0, 0.5, 1.0):
        io.write_fields(tmp_path, None, k, x + t * L, {"p": fields["p"] + t}, time=t)
    back = io.read_fields(tmp_path)
    assert back["times"] == [0.0, 0.5, 1.0] and back["time"] == 1.0
    np.testing.assert_array_equal(back["cell_nodes"], x + L)
    first = io.read_fields(tmp_path, step=0)
    np.testing.assert_array_equal(first["fields"]["p"], fields["p"])
    # a resumed run that writes t = 0.5 again replaces the steps at t >= 0.5
    io.write_fields(tmp_path, None, k, x, {"p": fields["p"] - 7.0}, time=0.5)
    back = io.read_fields(tmp_path)
    assert back["times"] == [0.0, 0.5]
    np.testing.assert_array_equal(back["fields"]["p"], fields["p"] - 7.0)
    with h5py.File(tmp_path / "fields.h5", "r") as f:  # top-level groups follow the latest step
        np.testing.assert_array_equal(f["fields/p"][()], (fields["p"] - 7.0).ravel())
    with meshio.xdmf.TimeSeriesReader(tmp_path / "fields.xdmf") as reader:
        pts, cells = reader.read_points_cells()
        assert reader.num_steps == 2 and cells[0].type == "triangle"
        t1, point_data, _ = reader.read_data(1)
        assert t1 == 0.5
        np.testing.assert_array_equal(point_data["p"], (fields["p"] - 7.0).ravel())
    # a snapshot write afterwards starts a fresh file
    io.write_fields(tmp_path, None, k, x, fields)
    assert io.read_fields(tmp_path)["times"] == []


def test_units_are_attributes_of_the_datasets(tmp_path):
    k = 2
    x, fields, _ = setup_fields(k)
    io.write_fields(tmp_path, None, k, x, {"p1_re": fields["p"], "q": fields["p"]})
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        assert f["fields/p1_re"].attrs["units"] == "Pa"        # pcaps's own field names
        assert f["lagrange/p1_re"].attrs["units"] == "Pa"
        assert "units" not in f["fields/q"].attrs                # an unknown one: none
        assert f["mesh/points"].attrs["units"] == "m"
    io.write_fields(tmp_path, None, k, x, {"q": fields["p"]}, units={"q": "K"})
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        assert f["fields/q"].attrs["units"] == "K"


def test_curve_series_reads_back_through_meshio(tmp_path):
    """The membrane grid: a polyline with nodal scalars and vectors, units, a series."""
    from pcaps.io.curve import write_curve

    n = 12
    phi = 2 * np.pi * np.arange(n) / n
    points = L * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    segments = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    units = {"tension_N_m": "N/m", "velocity_m_s": "m/s"}
    for t in (0.0, 1e-3, 2e-3):
        write_curve(tmp_path, None, points * (1 + t), segments,
                    {"tension_N_m": np.cos(phi) + t, "velocity_m_s": points * t}, units,
                    time=t)
    # a resumed run writes t = 1 ms again: the steps from there on are replaced
    write_curve(tmp_path, None, points, segments,
                {"tension_N_m": -np.cos(phi), "velocity_m_s": points}, units, time=1e-3)
    with h5py.File(tmp_path / "membrane.h5", "r") as f:
        assert f.attrs["layout"] == "series" and sorted(f["steps"]) == ["000000", "000001"]
        assert f["fields/tension_N_m"].attrs["units"] == "N/m"
        assert f["xdmf/velocity_m_s"].shape == (n, 3)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "membrane.xdmf") as reader:
        pts, cells = reader.read_points_cells()
        assert reader.num_steps == 2 and cells[0].type == "line"
        np.testing.assert_array_equal(cells[0].data, segments)
        t1, point_data, _ = reader.read_data(1)
        assert t1 == 1e-3
        np.testing.assert_array_equal(point_data["tension_N_m"], -np.cos(phi))
        np.testing.assert_array_equal(point_data["velocity_m_s"][:, :2], points)
    with pytest.raises(ValueError, match="no unit"):
        write_curve(tmp_path, None, points, segments, {"p": phi}, {})
    with pytest.raises(ValueError, match="segments"):
        write_curve(tmp_path, None, points, segments + 1, {}, {})


def test_write_fields_rejects_bad_input(tmp_path):
    x, fields, region = setup_fields(2)
    with pytest.raises(ValueError, match="cell_nodes"):
        io.write_fields(tmp_path, None, 2, x[:, :3], fields)
    with pytest.raises(ValueError, match="field 'p'"):
        io.write_fields(tmp_path, None, 2, x, {"p": fields["p"][:, :3]})
    with pytest.raises(ValueError, match="reserved"):
        io.write_fields(tmp_path, None, 2, x, {"cell_nodes": fields["p"]})
    with pytest.raises(ValueError, match="cell_region"):
        io.write_fields(tmp_path, None, 2, x, fields, cell_region=region[:-1])
    assert not (tmp_path / "fields.h5").exists()


# --------------------------------------------------------------------------
# VTU with VTK Lagrange triangles
# --------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2, 3])
def test_write_vtu(k, tmp_path):
    x, fields, region = setup_fields(k)
    path = tmp_path / "fields.vtu"
    io.write_vtu(path, k, x, fields, cell_region=region)
    mesh = meshio.read(path)
    nn = x.shape[1]
    assert mesh.points.shape == (len(x) * nn, 3)
    assert [c.type for c in mesh.cells] == ["VTK_LAGRANGE_TRIANGLE"]
    np.testing.assert_array_equal(mesh.cells[0].data, np.arange(len(x) * nn).reshape(len(x), nn))
    np.testing.assert_array_equal(mesh.points[:, :2], x.reshape(-1, 2))
    assert_close(mesh.point_data["p"], poly(k, mesh.points))
    np.testing.assert_array_equal(mesh.point_data["u"][:, :2], fields["u"].reshape(-1, 2))
    np.testing.assert_array_equal(mesh.point_data["u"][:, 2], 0.0)
    np.testing.assert_array_equal(mesh.cell_data["cell_region"][0], region)


# --------------------------------------------------------------------------
# Output directory, summary, time series
# --------------------------------------------------------------------------
def test_prepare_outdir(tmp_path):
    new = io.prepare_outdir(tmp_path / "a" / "b", force=False)
    assert new.is_dir()
    assert io.prepare_outdir(new, force=False) == new  # empty: fine

    run = tmp_path / "run"
    (run / "plots").mkdir(parents=True)
    (run / "checkpoint").mkdir()
    (run / "mydata").mkdir()
    for name in ("fields.h5", "fields.xdmf", "summary.json", "timeseries.csv", "mesh.msh",
                 "scene.resolved.toml", "plots/x.png", "checkpoint/c.h5", "notes.txt",
                 "mydata/fields.h5", "my_fields.h5"):
        (run / name).write_text("x")
    with pytest.raises(FileExistsError, match="--force") as err:
        io.prepare_outdir(run, force=False)
    assert str(run) in str(err.value)
    assert (run / "fields.h5").exists()

    io.prepare_outdir(run, force=True)
    left = sorted(str(p.relative_to(run)) for p in run.rglob("*"))
    assert left == ["my_fields.h5", "mydata", "mydata/fields.h5", "notes.txt"]

    with pytest.raises(FileExistsError, match="not a directory"):
        io.prepare_outdir(run / "notes.txt", force=True)


def test_write_summary(tmp_path):
    summary = {
        "scene": "shear",
        "ranks": np.int64(2),
        "observables": {"D": np.float64(0.125), "theta_rad": np.float32(0.5), "bad": np.nan},
        "solver": {"iterations": np.array([3, 4]), "ok": np.bool_(True)},
        "path": tmp_path,
    }
    path = io.write_summary(tmp_path / "out", None, summary)
    text = path.read_text()
    data = json.loads(text)
    assert data["ranks"] == 2 and data["observables"]["D"] == 0.125
    assert data["observables"]["bad"] is None
    assert data["solver"] == {"iterations": [3, 4], "ok": True}
    assert list(data) == sorted(data) and '\n  "observables": {\n    "D"' in text
    with pytest.raises(TypeError, match="serialisable"):
        io.write_summary(tmp_path, None, {"x": object()})


def test_write_timeseries(tmp_path):
    rows = [
        {"step": 0, "t_s": 0.0, "D": np.float64(0.1)},
        {"t_s": np.float64(1e-3), "step": 1, "D": 1 / 3, "snes_its": np.int32(4)},
    ]
    path = io.write_timeseries(tmp_path, None, rows)
    lines = path.read_text().splitlines()
    assert lines[0] == "t_s,step,D,snes_its"
    assert lines[1] == "0.0,0,0.1,"
    assert float(lines[2].split(",")[2]) == 1 / 3
    # and back: the cell a row did not have is NaN, the others exact
    series = io.read_timeseries(path)
    assert series["step"].tolist() == [0.0, 1.0]
    assert series["D"][1] == 1 / 3
    assert np.isnan(series["snes_its"][0]) and series["snes_its"][1] == 4.0


# --------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 3])
def test_plot_field_and_mesh(k, tmp_path):
    x, fields, region = setup_fields(k)
    theta = np.linspace(0, 2 * np.pi, 50)
    circle = L * np.stack([0.5 + 0.2 * np.cos(theta), 0.5 + 0.2 * np.sin(theta)], axis=1)
    plot_field(tmp_path / "plots" / "p.png", k, x, fields["p"], "p", "p (Pa)", curves=[circle])
    plot_field(tmp_path / "u.png", k, x, fields["u"], "|u|", "|u| (m/s)", cmap="magma",
               xlim=(0.2 * L, 0.6 * L), ylim=(0.2 * L, 0.6 * L))
    plot_mesh(tmp_path / "mesh.png", x, k, title="mesh", curves=[circle], cell_region=region)
    for name in ("plots/p.png", "u.png", "mesh.png"):
        data = (tmp_path / name).read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_MAGIC)


def test_si_prefixes_and_phases_as_fractions_of_pi():
    from pcaps.plot import phase_text, si_unit

    assert si_unit(4.9e5, "Pa") == (1e-3, "kPa")
    assert si_unit(2e-6, "m/s") == (1e6, "\u00b5m/s")
    assert si_unit(999.0, "Pa") == (1.0, "Pa") and si_unit(0.0, "Pa") == (1.0, "Pa")
    assert phase_text(15 * np.pi / 64) == "$15\\pi/64$"
    assert phase_text(np.pi / 2) == "$\\pi/2$" and phase_text(0.0) == "$0$"
    assert phase_text(-np.pi) == "$-\\pi$" and phase_text(0.7) == "0.7 rad"


def test_a_few_extreme_nodes_do_not_set_the_colour_scale(tmp_path):
    """Two spikes (at corners) cap the scale at the 99.9th percentile; the bar says so."""
    k = 3
    x = curved_cells(k, n=12)                          # 288 cells, 2 880 nodes
    p = 4.0e5 + 1e4 * np.sin(x[..., 0] / L)
    flat = p.reshape(-1)
    spikes = np.argsort(np.linalg.norm(x.reshape(-1, 2), axis=1))[:2]   # at (0, 0)
    flat[spikes] = 7.7e5
    fig = plot_field(tmp_path / "p.png", k, x, p, "RMS pressure", r"$p_1$", unit="Pa")
    ax, bar = fig.axes
    lo, hi = ax.collections[0].get_clim()
    assert hi < 420.0 and lo > 380.0                     # kPa: the spikes left out
    assert bar.get_ylabel() == "$p_1$ (kPa)"
    assert bar.get_xlabel().startswith("max 770 kPa at (0, 0)")
    assert ax.get_title() == "RMS pressure"
    # given limits are kept as they are
    fig = plot_field(tmp_path / "q.png", k, x, p, "q", "q", unit="Pa", vmin=0.0, vmax=8e5)
    assert fig.axes[0].collections[0].get_clim() == (0.0, 800.0)


def test_edge_polylines_pass_through_edge_nodes():
    from pcaps.plot import _edge_polylines

    k = 3
    x = curved_cells(k)
    lines = _edge_polylines(x, k, 3 * k + 1).reshape(len(x), 3, 3 * k + 1, 2)
    for e, (a, b) in enumerate([(0, 1), (1, 2), (2, 0)]):
        nodes = [a, 3 + 2 * e, 4 + 2 * e, b]
        np.testing.assert_allclose(lines[:, e, ::3], x[:, nodes], rtol=0, atol=1e-12 * L)


# --------------------------------------------------------------------------
# MPI: the parallel file equals the serial one
# --------------------------------------------------------------------------
@pytest.fixture
def shared_tmp():
    comm = MPI.COMM_WORLD
    name = tempfile.mkdtemp(prefix="pcaps-test-io-", dir="/tmp") if comm.rank == 0 else None
    path = Path(comm.bcast(name, root=0))
    yield path
    comm.Barrier()
    if comm.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


def h5_contents(path):
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            attrs = {a: np.asarray(obj.attrs[a]).tolist() for a in obj.attrs}
            data = obj[()] if isinstance(obj, h5py.Dataset) else None
            out[name] = (attrs, data)

        f.visititems(visit)
        out["/"] = ({a: np.asarray(f.attrs[a]).tolist() for a in f.attrs}, None)
        links = sorted(n for n in f if isinstance(f.get(n, getlink=True), h5py.SoftLink))
    return out, links


def assert_same_h5(a, b):
    (ca, la), (cb, lb) = h5_contents(a), h5_contents(b)
    assert sorted(ca) == sorted(cb) and la == lb
    for name in ca:
        assert ca[name][0] == cb[name][0], name
        if ca[name][1] is not None:
            assert ca[name][1].dtype == cb[name][1].dtype, name
            np.testing.assert_array_equal(ca[name][1], cb[name][1], err_msg=name)


@pytest.mark.mpi
@pytest.mark.parametrize("split", ["even", "first_rank_empty"])
@pytest.mark.parametrize("writer", ["native", "gather"])
def test_parallel_write_equals_serial(split, writer, shared_tmp, monkeypatch):
    comm = MPI.COMM_WORLD
    if writer == "gather":  # the fallback for an h5py without MPI
        monkeypatch.setattr(io.fields, "_h5py_has_mpi", lambda: False)
    k = 3
    x, fields, region = setup_fields(k)
    if split == "even":
        bounds = np.linspace(0, len(x), comm.size + 1).astype(int)
    else:  # rank 0 holds no cell (on one rank: nothing to split)
        bounds = np.linspace(0, len(x), max(comm.size, 2)).astype(int)
        bounds = np.concatenate([[0], bounds])[-comm.size - 1 :]
    mine = slice(bounds[comm.rank], bounds[comm.rank + 1])
    local = {n: v[mine] for n, v in fields.items()}

    par, ser = shared_tmp / "par", shared_tmp / "ser"
    io.write_fields(par, comm, k, x[mine], local, cell_region=region[mine])
    for t in (0.0, 2.0):
        io.write_fields(par / "series", comm, k, x[mine] + t, local, time=t)
    io.write_vtu(par / "fields.vtu", k, x[mine], local, comm=comm, cell_region=region[mine])
    plot_field(par / "plots" / "p.png", k, x[mine], local["p"], "p", "p (Pa)", comm=comm)
    plot_mesh(par / "plots" / "mesh.png", x[mine], k, comm=comm)
    if comm.rank == 0:
        self_ = MPI.COMM_SELF
        io.write_fields(ser, self_, k, x, fields, cell_region=region)
        for t in (0.0, 2.0):
            io.write_fields(ser / "series", self_, k, x + t, fields, time=t)
        io.write_vtu(ser / "fields.vtu", k, x, fields, cell_region=region)
    comm.Barrier()

    if comm.rank == 0:
        for sub in ("", "series"):
            assert_same_h5(par / sub / "fields.h5", ser / sub / "fields.h5")
            xdmf_par, xdmf_ser = par / sub / "fields.xdmf", ser / sub / "fields.xdmf"
            assert xdmf_par.read_text() == xdmf_ser.read_text()
        assert (par / "fields.vtu").read_bytes() == (ser / "fields.vtu").read_bytes()
        for png in ("p.png", "mesh.png"):
            assert (par / "plots" / png).read_bytes().startswith(PNG_MAGIC)
        np.testing.assert_array_equal(io.read_fields(par)["fields"]["p"], fields["p"])
    comm.Barrier()


@pytest.mark.mpi
def test_parallel_errors_raise_on_all_ranks(shared_tmp):
    comm = MPI.COMM_WORLD
    run = shared_tmp / "run"
    if comm.rank == 0:
        run.mkdir()
        (run / "notes.txt").write_text("mine")
    comm.Barrier()
    with pytest.raises(FileExistsError, match="--force"):
        io.prepare_outdir(run, force=False, comm=comm)
    assert io.prepare_outdir(run, force=True, comm=comm) == run
    # a bad shape on one rank only: every rank raises, nobody waits in a collective
    x, fields, _ = setup_fields(1)
    if comm.rank == comm.size - 1:
        fields = {"p": fields["p"][:, :2]}
    with pytest.raises(ValueError, match="field 'p'"):
        io.write_fields(run, comm, 1, x, fields)
    # ranks that disagree on the field names
    names = {"p": setup_fields(1)[1]["p"]} if comm.rank == 0 else {"q": setup_fields(1)[1]["p"]}
    if comm.size > 1:
        with pytest.raises(ValueError, match="disagree"):
            io.write_fields(run, comm, 1, x, names)
    comm.Barrier()
