"""Fields of a run: HDF5 + XDMF snapshots and time series, VTU Lagrange cells.

See :mod:`pcaps.io` for the file layout.
"""

from __future__ import annotations

import base64
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pcaps.io.lattice import (
    VTK_LAGRANGE_TRIANGLE,
    _check_degree,
    subtriangulation,
    vtk_lagrange_triangle_permutation,
)
from pcaps.io.parallel import (
    _as_comm,
    _atomic_write_text,
    _on_root,
    _raise_together,
    gather_cells,
)

FORMAT_NAME = "pcaps-fields"
FORMAT_VERSION = 1
_GROUPS = ("mesh", "fields", "xdmf", "lagrange")
#: the units of pcaps's fields (attribute ``units``): first-order displacement, velocity,
#: pressure (complex amplitudes' parts, e^{+i omega t}), RMS, energy density; mean flow
FIELD_UNITS = {"xi_re": "m", "xi_im": "m", "v1_re": "m/s", "v1_im": "m/s",
               "p1_re": "Pa", "p1_im": "Pa", "p1_rms": "Pa", "energy_density": "J/m^3",
               "v2": "m/s", "p2": "Pa", "v2_free": "m/s", "p2_free": "Pa"}
_RESERVED_NAMES = ("cell_nodes", "cell_region")

def _validate_local(
    k: Any,
    cell_nodes: Any,
    fields: Mapping[str, Any],
    cell_region: Any,
) -> tuple[int, NDArray[np.float64], dict[str, NDArray[np.float64]], NDArray[np.int32] | None]:
    """Check shapes and types of one rank's data; return normalised arrays."""
    k = _check_degree(k)
    nn = (k + 1) * (k + 2) // 2
    x = np.asarray(cell_nodes)
    if x.ndim != 3 or x.shape[1:] != (nn, 2):
        raise ValueError(
            f"cell_nodes must have shape (ncells, {nn}, 2) for k={k}, got {x.shape}"
        )
    if np.iscomplexobj(x) or not np.all(np.isfinite(x)):
        raise ValueError("cell_nodes must be real and finite")
    x = np.ascontiguousarray(x, dtype=np.float64)
    ncells = x.shape[0]
    out: dict[str, NDArray[np.float64]] = {}
    if not isinstance(fields, Mapping):
        raise TypeError(f"fields must be a mapping name -> array, got {type(fields).__name__}")
    for name, value in fields.items():
        if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
            raise ValueError(f"invalid field name {name!r} (non-empty, no '/', no leading '.')")
        if name in _RESERVED_NAMES:
            raise ValueError(f"field name {name!r} is reserved; choose another name")
        v = np.asarray(value)
        if np.iscomplexobj(v):
            raise ValueError(f"field {name!r} is complex; write real and imaginary parts")
        ok = v.ndim == 2 and v.shape == (ncells, nn)
        ok = ok or (v.ndim == 3 and v.shape[:2] == (ncells, nn) and v.shape[2] in (2, 3))
        if not ok:
            raise ValueError(
                f"field {name!r} must have shape ({ncells}, {nn}) or ({ncells}, {nn}, 2|3), "
                f"got {v.shape}"
            )
        out[name] = np.ascontiguousarray(v, dtype=np.float64)
    region = None
    if cell_region is not None:
        r = np.asarray(cell_region)
        if r.shape != (ncells,) or not (r.size == 0 or np.issubdtype(r.dtype, np.integer)):
            raise ValueError(
                f"cell_region must be an integer array of shape ({ncells},), got "
                f"{r.dtype} {r.shape}"
            )
        region = np.ascontiguousarray(r, dtype=np.int32)
    return k, x, out, region


def _validate_collective(
    comm: Any, k: Any, cell_nodes: Any, fields: Mapping[str, Any], cell_region: Any
) -> tuple[int, NDArray[np.float64], dict[str, NDArray[np.float64]], NDArray[np.int32] | None]:
    """Validate on every rank, then check that the ranks agree (Collective)."""
    error: Exception | None = None
    data = None
    signature: Any = None
    try:
        data = _validate_local(k, cell_nodes, fields, cell_region)
        signature = (
            data[0],
            sorted((n, v.shape[2:]) for n, v in data[2].items()),
            data[3] is not None,
        )
    except Exception as exc:
        error = exc
    _raise_together(comm, error)
    signatures = comm.allgather(signature)
    if any(s != signatures[0] for s in signatures):
        raise ValueError(
            "ranks disagree on the degree, the field names/components or on whether "
            f"cell_region is given: {signatures}"
        )
    assert data is not None
    return data


# --------------------------------------------------------------------------
# HDF5 + XDMF
# --------------------------------------------------------------------------
def _h5py_has_mpi() -> bool:
    import h5py

    return bool(h5py.get_config().mpi)


def _local_datasets(
    k: int,
    x: NDArray[np.float64],
    fields: Mapping[str, NDArray[np.float64]],
    region: NDArray[np.int32] | None,
    cell_offset: int,
) -> dict[str, tuple[NDArray[Any], int]]:
    """Datasets of one rank: relative path -> (array, rows per cell)."""
    nn = x.shape[1]
    sub = subtriangulation(k)
    ns = sub.shape[0]
    ncells = x.shape[0]
    base = (np.arange(ncells, dtype=np.int64) + cell_offset) * nn
    tris = (base[:, None, None] + sub[None, :, :]).reshape(ncells * ns, 3)
    out: dict[str, tuple[NDArray[Any], int]] = {
        "mesh/points": (x.reshape(ncells * nn, 2), nn),
        "mesh/triangles": (tris, ns),
        "lagrange/cell_nodes": (x, 1),
    }
    if region is not None:
        out["mesh/cell_region"] = (np.repeat(region, ns), ns)
        out["lagrange/cell_region"] = (region, 1)
    for name in sorted(fields):
        v = fields[name]
        flat = v.reshape((ncells * nn,) + v.shape[2:])
        out[f"fields/{name}"] = (flat, nn)
        out[f"lagrange/{name}"] = (v, 1)
        if v.ndim == 3 and v.shape[2] == 2:
            pad = np.zeros((flat.shape[0], 3), dtype=np.float64)
            pad[:, :2] = flat
            out[f"xdmf/{name}"] = (pad, nn)
    return out


def _write_step(
    f: Any,
    group: str,
    datasets: Mapping[str, tuple[NDArray[Any], int]],
    k: int,
    total_cells: int,
    cell_offset: int,
    units: Mapping[str, str] | None = None,
) -> None:
    """Create the datasets of one step in ``f`` and write this rank's slab.

    With the mpio driver every rank calls this with identical metadata
    (collective creation) and writes its own rows independently.
    """
    g = f.require_group(group) if group != "/" else f
    for sub in _GROUPS:
        g.require_group(sub)
    for rel, (arr, per_cell) in datasets.items():
        shape = (total_cells * per_cell,) + arr.shape[1:]
        dset = g.create_dataset(rel, shape=shape, dtype=arr.dtype)
        if arr.shape[0] > 0:
            start = cell_offset * per_cell
            dset[start : start + arr.shape[0]] = arr
        if units and (name := rel.split("/", 1)[1]) in units:
            dset.attrs["units"] = units[name]
        elif rel in ("mesh/points", "lagrange/cell_nodes"):
            dset.attrs["units"] = "m"
    g["lagrange"].attrs["degree"] = np.int64(k)
    g["lagrange"].attrs["ordering"] = (
        "vertices (0,0),(1,0),(0,1); edges 0-1, 1-2, 2-0 from first to second vertex; "
        "interior (k=3: (1/3,1/3))"
    )


def _series_plan(path: Path, time: float) -> dict[str, Any]:
    """Inspect an existing file (rank 0) and decide how to add a step at ``time``."""
    import h5py

    plan: dict[str, Any] = {"mode": "w", "delete": [], "index": 0}
    if not path.exists():
        return plan
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("layout") != "series" or "steps" not in f:
                return plan
            steps = {name: float(g.attrs["time"]) for name, g in f["steps"].items()}
    except (OSError, KeyError):
        return plan
    delete = sorted(n for n, t in steps.items() if t >= time)
    keep = [int(n) for n in steps if n not in delete]
    return {"mode": "a", "delete": delete, "index": max(keep) + 1 if keep else 0}


def _write_h5(
    path: Path,
    comm: Any,
    datasets: Mapping[str, tuple[NDArray[Any], int]],
    k: int,
    total_cells: int,
    cell_offset: int,
    time: float | None,
    plan: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
) -> None:
    """Open the file (mpio when ``comm`` is given) and write one snapshot or step."""
    import h5py

    kwargs = {} if comm is None else {"driver": "mpio", "comm": comm}
    with h5py.File(path, plan["mode"], **kwargs) as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        if time is None:
            f.attrs["layout"] = "snapshot"
            _write_step(f, "/", datasets, k, total_cells, cell_offset, units)
            return
        _append_step(f, plan, time, _GROUPS, lambda group: _write_step(
            f, group, datasets, k, total_cells, cell_offset, units))


def _append_step(f: Any, plan: Mapping[str, Any], time: float, groups: Sequence[str],
                 write: Any) -> None:
    """Add a series step to ``f`` (``write(group)`` fills it); the root links to it."""
    import h5py

    f.attrs["layout"] = "series"
    steps = f.require_group("steps")
    for name in plan["delete"]:
        del steps[name]
    name = f"{plan['index']:06d}"
    write(f"steps/{name}")
    steps[name].attrs["time"] = np.float64(time)
    for grp in groups:
        if f.get(grp, getlink=True) is not None:
            del f[grp]
        f[grp] = h5py.SoftLink(f"/steps/{name}/{grp}")
    f.attrs["time"] = np.float64(time)


def _data_item(parent: ET.Element, h5name: str, dset: Any, dims: Sequence[int]) -> None:
    kind = {"f": "Float", "i": "Int", "u": "UInt"}[dset.dtype.kind]
    item = ET.SubElement(
        parent,
        "DataItem",
        Dimensions=" ".join(str(d) for d in dims),
        DataType=kind,
        Precision=str(dset.dtype.itemsize),
        Format="HDF",
    )
    item.text = f"{h5name}:{dset.name}"


def _xdmf_grid(parent: ET.Element, h5name: str, g: Any, name: str, time: float | None) -> None:
    """Describe one step (an h5py group with mesh/fields/xdmf) as an XDMF grid."""
    grid = ET.SubElement(parent, "Grid", Name=name, GridType="Uniform")
    if time is not None:
        ET.SubElement(grid, "Time", Value=repr(float(time)))
    # a triangulation (fields.h5) or a polyline of segments (a curve, pcaps.io.curve)
    curve = "segments" in g["mesh"]
    pts, tris = g["mesh/points"], g["mesh/segments" if curve else "mesh/triangles"]
    ntris = tris.shape[0]
    topo = ET.SubElement(
        grid,
        "Topology",
        TopologyType="Polyline" if curve else "Triangle",
        NumberOfElements=str(ntris),
        NodesPerElement="2" if curve else "3",
    )
    _data_item(topo, h5name, tris, tris.shape)
    geom = ET.SubElement(grid, "Geometry", GeometryType="XY")
    _data_item(geom, h5name, pts, pts.shape)
    for fname in sorted(g["fields"]):
        d = g["fields"][fname]
        if d.ndim == 1:
            att = ET.SubElement(
                grid, "Attribute", Name=fname, AttributeType="Scalar", Center="Node"
            )
            _data_item(att, h5name, d, d.shape)
        else:
            src = g["xdmf"][fname] if fname in g["xdmf"] else d
            att = ET.SubElement(
                grid, "Attribute", Name=fname, AttributeType="Vector", Center="Node"
            )
            _data_item(att, h5name, src, src.shape)
    if "cell_region" in g["mesh"]:
        d = g["mesh/cell_region"]
        att = ET.SubElement(
            grid, "Attribute", Name="cell_region", AttributeType="Scalar", Center="Cell"
        )
        _data_item(att, h5name, d, d.shape)


def _write_xdmf(h5path: Path, xdmf_path: Path) -> None:
    """Write the XDMF 3 description of ``h5path`` (serial, from its contents)."""
    import h5py

    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    with h5py.File(h5path, "r") as f:
        if f.attrs.get("layout") == "series":
            coll = ET.SubElement(
                domain, "Grid", Name="fields", GridType="Collection", CollectionType="Temporal"
            )
            steps = f["steps"]
            for name in sorted(steps, key=int):
                g = steps[name]
                _xdmf_grid(coll, h5path.name, g, f"step_{name}", float(g.attrs["time"]))
        else:
            _xdmf_grid(domain, h5path.name, f, "fields", None)
    ET.indent(root, space="  ")
    text = '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    _atomic_write_text(xdmf_path, text)


def write_fields(
    outdir: str | os.PathLike[str],
    comm: Any,
    k: int,
    cell_nodes: ArrayLike,
    fields: Mapping[str, ArrayLike],
    cell_region: ArrayLike | None = None,
    basename: str = "fields",
    time: float | None = None,
    units: Mapping[str, str] | None = None,
) -> None:
    """Write per-cell Lagrange fields to ``outdir/<basename>.h5`` and ``.xdmf``.

    Collective on ``comm``.

    Parameters
    ----------
    outdir : path-like
        Output directory; created (by rank 0) if missing.
    comm : mpi4py.MPI.Comm, petsc4py.PETSc.Comm or None
        Communicator of the ranks that hold the cells (None: serial).
    k : int
        Lagrange degree, 1, 2 or 3 (the same on all ranks).
    cell_nodes : array_like
        ``(ncells, nn, 2)`` physical coordinates (m) of the rank's own cells'
        Lagrange nodes in the ordering of :func:`lagrange_lattice`.
    fields : mapping of str to array_like
        ``name -> (ncells, nn)`` (scalar) or ``(ncells, nn, ncomp)`` with
        ``ncomp`` 2 or 3 (vector) nodal values, per cell. All ranks must pass
        the same names and component counts.
    cell_region : array_like, optional
        ``(ncells,)`` integer region tag of each cell, written as a cell field on
        the sub-triangles (``Center="Cell"``). Given on all ranks or on none.
    basename : str, optional
        File name stem (default ``"fields"``).
    time : float, optional
        If None (default) the file holds one snapshot and is overwritten. If
        given, a step at this time is appended to a time series; existing steps
        at times ``>= time`` are replaced first (so a resumed run rewrites the
        steps after its checkpoint cleanly); a snapshot file at the same path
        is replaced by a new series.
    units : mapping of str to str, optional
        ``name -> unit`` (SI, e.g. ``"Pa"``), written as the attribute ``units``
        of the field's datasets (the coordinates always carry ``"m"``); default
        :data:`FIELD_UNITS`.

    Notes
    -----
    Each rank writes its slab at offsets from an ``MPI.Exscan`` of its cell
    count, through h5py's ``mpio`` driver when ``comm.size > 1`` and h5py is
    MPI-enabled, else the data are gathered and rank 0 writes. The rank
    ordering defines the global cell numbering, so a parallel file equals the
    serial file of the cells concatenated in rank order. Only rank 0 writes the
    XDMF text, rebuilt from the HDF5 contents.
    """
    comm = _as_comm(comm)
    units = FIELD_UNITS if units is None else units
    kk, x, fdata, region = _validate_collective(comm, k, cell_nodes, fields, cell_region)
    if not basename or "/" in basename or basename != basename.strip():
        raise ValueError(f"invalid basename {basename!r}")
    if time is not None and not math.isfinite(float(time)):
        raise ValueError(f"time must be finite, got {time!r}")
    t = None if time is None else float(time)
    if comm.size > 1:
        times = comm.allgather(t)
        if any(ti != times[0] for ti in times):
            raise ValueError(f"ranks disagree on the time: {times}")
    out = Path(outdir)
    _on_root(comm, lambda: out.mkdir(parents=True, exist_ok=True))
    h5path = out / f"{basename}.h5"

    ncells = x.shape[0]
    offset = comm.exscan(ncells)
    offset = 0 if comm.rank == 0 or offset is None else int(offset)
    total = int(comm.allreduce(ncells))
    plan: Mapping[str, Any] = {"mode": "w", "delete": [], "index": 0}
    if t is not None:
        plan = comm.bcast(_on_root(comm, lambda: _series_plan(h5path, t)), root=0)

    if comm.size > 1 and _h5py_has_mpi():
        datasets = _local_datasets(kk, x, fdata, region, offset)
        error: Exception | None = None
        try:
            _write_h5(h5path, comm, datasets, kk, total, offset, t, plan, units)
        except Exception as exc:  # the file ops are collective: fail together
            error = exc
        _raise_together(comm, error)
    else:
        arrays = [x] + [fdata[n] for n in sorted(fdata)] + ([region] if region is not None else [])
        gathered = gather_cells(comm, *arrays)

        def serial_write() -> None:
            assert gathered is not None
            gx = gathered[0]
            gf = dict(zip(sorted(fdata), gathered[1 : 1 + len(fdata)], strict=True))
            gr = gathered[-1] if region is not None else None
            datasets = _local_datasets(kk, gx, gf, gr, 0)
            _write_h5(h5path, None, datasets, kk, total, 0, t, plan, units)

        _on_root(comm, serial_write)
    _on_root(comm, lambda: _write_xdmf(h5path, out / f"{basename}.xdmf"))


def _resolve_h5(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if p.is_dir():
        return p / "fields.h5"
    if p.suffix == ".xdmf":
        return p.with_suffix(".h5")
    return p


def read_fields(path: str | os.PathLike[str], step: int | None = None) -> dict[str, Any]:
    """Read a file written by :func:`write_fields` (serial).

    Parameters
    ----------
    path : path-like
        The ``.h5`` file, its ``.xdmf`` companion, or the output directory
        (then ``fields.h5`` in it).
    step : int, optional
        For a time series, the step to read (position in time order; negative
        counts from the end). Default: the latest step. Ignored for a snapshot.

    Returns
    -------
    dict
        ``k`` (int), ``cell_nodes`` (C, nn, 2), ``fields`` (name -> (C, nn[, ncomp])
        native per-cell nodal values), ``cell_region`` ((C,) or None), ``points``
        (N, 2) and ``triangles`` (M, 3) of the sub-triangulation, ``point_fields``
        (name -> (N[, ncomp]) values on ``points``), ``time`` (float or None) and
        ``times`` (all times of a series, empty for a snapshot).
    """
    import h5py

    h5path = _resolve_h5(path)
    with h5py.File(h5path, "r") as f:
        if f.attrs.get("format") != FORMAT_NAME:
            raise ValueError(f"{h5path} is not a pcaps fields file")
        times: list[float] = []
        time = None
        g = f
        if f.attrs.get("layout") == "series":
            names = sorted(f["steps"], key=int)
            times = [float(f["steps"][n].attrs["time"]) for n in names]
            i = len(names) - 1 if step is None else step
            g = f["steps"][names[i]]
            time = times[i]
        lag = g["lagrange"]
        native = {n: lag[n][()] for n in lag if n not in _RESERVED_NAMES}
        return {
            "k": int(lag.attrs["degree"]),
            "cell_nodes": lag["cell_nodes"][()],
            "fields": native,
            "cell_region": lag["cell_region"][()] if "cell_region" in lag else None,
            "points": g["mesh/points"][()],
            "triangles": g["mesh/triangles"][()],
            "point_fields": {n: g["fields"][n][()] for n in g["fields"]},
            "time": time,
            "times": times,
        }


# --------------------------------------------------------------------------
# VTU with VTK Lagrange cells
# --------------------------------------------------------------------------
def _vtu_array(parent: ET.Element, data: NDArray[Any], vtk_type: str, **attrs: str) -> None:
    """Append a base64 ``binary`` DataArray (UInt64 byte-count header)."""
    raw = np.ascontiguousarray(data).tobytes()
    payload = np.array([len(raw)], dtype="<u8").tobytes() + raw
    el = ET.SubElement(parent, "DataArray", {"type": vtk_type, "format": "binary", **attrs})
    el.text = base64.b64encode(payload).decode("ascii")


def write_vtu(
    path: str | os.PathLike[str],
    k: int,
    cell_nodes: ArrayLike,
    fields: Mapping[str, ArrayLike],
    comm: Any = None,
    cell_region: ArrayLike | None = None,
) -> None:
    """Write the fields on VTK Lagrange triangles (type 69) to a ``.vtu`` file.

    Collective on ``comm`` (the cells are gathered and rank 0 writes); serial
    when ``comm`` is None.

    Parameters
    ----------
    path : path-like
        Output ``.vtu`` file (parent directory created if missing).
    k : int
        Lagrange degree, 1, 2 or 3.
    cell_nodes : array_like
        ``(ncells, nn, 2)`` node coordinates (m), ordering of
        :func:`lagrange_lattice`.
    fields : mapping of str to array_like
        ``name -> (ncells, nn)`` or ``(ncells, nn, ncomp)`` nodal values; 2-component
        vectors are padded with z = 0.
    comm : mpi4py.MPI.Comm or None, optional
        Communicator; None for a serial write.
    cell_region : array_like, optional
        ``(ncells,)`` integer region tag, written as cell data.

    Notes
    -----
    Points are duplicated per cell (exact, discontinuities allowed); the node
    order is VTK's (:func:`vtk_lagrange_triangle_permutation`, the identity for
    k <= 3). Arrays are base64-encoded little-endian binary with a UInt64
    header. In ParaView raise "Nonlinear Subdivision Level" to see curved cells.
    """
    comm = _as_comm(comm)
    kk, x, fdata, region = _validate_collective(comm, k, cell_nodes, fields, cell_region)
    names = sorted(fdata)
    arrays = [x] + [fdata[n] for n in names] + ([region] if region is not None else [])
    gathered = gather_cells(comm, *arrays)

    def write() -> None:
        assert gathered is not None
        gx = gathered[0]
        gf = dict(zip(names, gathered[1 : 1 + len(names)], strict=True))
        gr = gathered[-1] if region is not None else None
        perm = vtk_lagrange_triangle_permutation(kk)
        ncells, nn = gx.shape[:2]
        pts = np.zeros((ncells * nn, 3), dtype="<f8")
        pts[:, :2] = gx[:, perm, :].reshape(-1, 2)
        root = ET.Element(
            "VTKFile",
            type="UnstructuredGrid",
            version="1.0",
            byte_order="LittleEndian",
            header_type="UInt64",
        )
        piece = ET.SubElement(
            ET.SubElement(root, "UnstructuredGrid"),
            "Piece",
            NumberOfPoints=str(ncells * nn),
            NumberOfCells=str(ncells),
        )
        pdata = ET.SubElement(piece, "PointData")
        for n in names:
            v = gf[n][:, perm].reshape((ncells * nn,) + gf[n].shape[2:])
            if v.ndim == 2 and v.shape[1] == 2:
                v = np.concatenate([v, np.zeros((v.shape[0], 1))], axis=1)
            extra = {} if v.ndim == 1 else {"NumberOfComponents": str(v.shape[1])}
            _vtu_array(pdata, v.astype("<f8"), "Float64", Name=n, **extra)
        if gr is not None:
            cdata = ET.SubElement(piece, "CellData")
            _vtu_array(cdata, gr.astype("<i4"), "Int32", Name="cell_region")
        points = ET.SubElement(piece, "Points")
        _vtu_array(points, pts, "Float64", NumberOfComponents="3")
        cells = ET.SubElement(piece, "Cells")
        conn = np.arange(ncells * nn, dtype="<i8")
        offsets = (np.arange(1, ncells + 1, dtype="<i8")) * nn
        types = np.full(ncells, VTK_LAGRANGE_TRIANGLE, dtype="u1")
        _vtu_array(cells, conn, "Int64", Name="connectivity")
        _vtu_array(cells, offsets, "Int64", Name="offsets")
        _vtu_array(cells, types, "UInt8", Name="types")
        ET.indent(root, space="  ")
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_text(out, '<?xml version="1.0"?>\n' + ET.tostring(root, "unicode") + "\n")

    _on_root(comm, write)


