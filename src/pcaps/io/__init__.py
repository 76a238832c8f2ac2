"""Output files of a pcaps run: fields (HDF5 + XDMF, VTU), summary, time series.

The finite-element data handed to this module is *per cell*: for each of the
rank's own triangles the physical coordinates of its ``nn = (k+1)(k+2)/2``
Lagrange nodes (curved cells allowed) and the nodal values of every field, in
the reference ordering of :func:`lagrange_lattice`. Points are therefore
duplicated per cell, which is exact and represents fields that jump across an
interface (the mean pressure across the membrane) without any special case.

Files written (the output contract of docs/design.md section 5):

``fields.h5``
    ``/mesh/points`` (N, 2) float64, ``/mesh/triangles`` (M, 3) int64 (the k^2
    P1 sub-triangles of every cell, global numbering), ``/mesh/cell_region`` (M,)
    int32; ``/fields/<name>`` (N,) or (N, ncomp) float64; ``/xdmf/<name>`` (N, 3)
    the 2-component vectors padded with z = 0 for ParaView; and the native
    high-order data ``/lagrange`` (attribute ``degree``), ``/lagrange/cell_nodes``
    (C, nn, 2), ``/lagrange/<name>`` (C, nn[, ncomp]), ``/lagrange/cell_region``
    (C,) from which the FE data are recovered exactly. Root attributes:
    ``format = "pcaps-fields"``, ``format_version``, ``layout`` (``"snapshot"`` or
    ``"series"``). In a series each step lives in ``/steps/<nnnnnn>/`` (attribute
    ``time``) with the same sub-layout, and ``/mesh``, ``/fields``, ``/xdmf``,
    ``/lagrange`` are soft links to the latest step.
``fields.xdmf``
    XDMF 3 description of the sub-triangulation for ParaView (one uniform grid,
    or a temporal collection of grids for a series; the mesh moves, so every
    step has its own geometry).
``summary.json``, ``timeseries.csv``
    Written by rank 0 with :func:`write_summary` and :func:`write_timeseries`.

All collective functions validate their input on every rank and agree on the
outcome before any collective file operation, so that an error is raised on
all ranks together and no rank is left waiting.
"""


from pcaps.io.fields import FORMAT_NAME, FORMAT_VERSION, read_fields, write_fields, write_vtu
from pcaps.io.lattice import (
    VTK_LAGRANGE_TRIANGLE,
    _vtk_lagrange_triangle_pcoords,
    lagrange_lattice,
    subtriangulation,
    vtk_lagrange_triangle_permutation,
)
from pcaps.io.parallel import _as_comm, _on_root, gather_cells
from pcaps.io.run_files import (
    CHECKPOINT,
    CHECKPOINT_VERSION,
    OWNED_DIRS,
    OWNED_FILE_PATTERNS,
    OutputDirError,
    prepare_outdir,
    read_checkpoint,
    read_timeseries,
    write_checkpoint,
    write_summary,
    write_timeseries,
)

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_VERSION",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "OWNED_DIRS",
    "OWNED_FILE_PATTERNS",
    "OutputDirError",
    "VTK_LAGRANGE_TRIANGLE",
    "_as_comm",
    "_on_root",
    "_vtk_lagrange_triangle_pcoords",
    "gather_cells",
    "lagrange_lattice",
    "prepare_outdir",
    "read_checkpoint",
    "read_fields",
    "subtriangulation",
    "vtk_lagrange_triangle_permutation",
    "write_checkpoint",
    "write_fields",
    "write_summary",
    "read_timeseries",
    "write_timeseries",
    "write_vtu",
]
