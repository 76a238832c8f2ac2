"""The one mesh builder: scene or :class:`MeshSpec` + communicator -> :class:`Mesh`.

Every mesh of pcaps comes from here -- the runs, the verification studies, the
benchmarks and the remeshing around a deformed membrane:

* :func:`build_mesh` meshes a :class:`~pcaps.mesh.generate.MeshSpec` with gmsh on rank 0
  of the communicator (into ``path``, or a temporary file removed afterwards), reads it
  on all ranks, distributes it and builds the isoparametric geometry;
* :func:`scene_mesh` does that for a scene: its spec (:meth:`MeshSpec.from_scene`, in
  metres), the exact interface curve (:func:`scene_curve`) and the length unit
  ``a0`` of :class:`pcaps.materials.Scales`;
* :func:`remesh` meshes the same spec -- wall layers, wall strip, interface layers,
  sizes -- around a membrane given by its curve elements: the interface becomes a
  :class:`~pcaps.mesh.generate.PolygonSpec` through the element vertices and its curved
  nodes come from a :class:`~pcaps.mesh.curve.NodalCurve`, so the new mesh carries the
  same membrane discretization node by node.

:class:`MeshFiles` caches the gmsh files of repeated specs for a process (the
verification studies solve several problems on one mesh).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from pcaps.mesh.curve import EllipseCurve, NodalCurve
from pcaps.mesh.generate import MeshSpec, MeshStats, PolygonSpec, generate_msh
from pcaps.mesh.plex import Mesh


def petsc_comm(comm) -> PETSc.Comm:
    """Return the PETSc communicator of ``comm`` (PETSc or mpi4py; None: ``COMM_WORLD``)."""
    if comm is None:
        return PETSc.COMM_WORLD
    if isinstance(comm, PETSc.Comm):
        return comm
    return PETSc.Comm(comm)


def scene_curve(scene, scale: float = 1.0) -> EllipseCurve | None:
    """Return the scene's rest-shape interface as an :class:`EllipseCurve` in units of ``scale``."""
    if scene["capsule.kind"] == "none":
        return None
    cx, cy = scene["capsule.center_m"]
    d = scene.derived
    return EllipseCurve((cx / scale, cy / scale), d["a1_m"] / scale, d["a2_m"] / scale,
                        scene["capsule.orientation_rad"])


def scene_length_scale(scene) -> float:
    """Return the mesh unit of a scene's problems: ``a0``, or 1 um without a capsule (m)."""
    return float(scene["capsule.radius_m"]) if scene["capsule.kind"] != "none" else 1e-6


def build_mesh(spec: MeshSpec, comm=None, *, order: int = 3,
               curve: EllipseCurve | NodalCurve | None = None, scale: float = 1.0,
               path: str | Path | None = None) -> tuple[Mesh, MeshStats]:
    """Mesh ``spec`` (gmsh on rank 0), read and distribute it (collective on ``comm``).

    Parameters
    ----------
    spec : MeshSpec
        Geometry and resolution, in metres (or any unit: ``scale`` is the mesh unit).
    comm : PETSc or mpi4py communicator, optional
        Default ``PETSc.COMM_WORLD``.
    order : int
        Geometry degree of the mesh.
    curve : EllipseCurve or NodalCurve, optional
        The exact interface, in the units of ``spec``.
    scale : float
        The mesh is used in units of ``scale`` (coordinates divided by it).
    path : path, optional
        Keep the gmsh file here (default: a temporary file, removed).

    Returns
    -------
    (Mesh, MeshStats)
    """
    pcomm = petsc_comm(comm)
    mcomm = pcomm.tompi4py()
    folder = None
    if path is None:
        folder = tempfile.mkdtemp(prefix="pcaps-mesh-") if mcomm.rank == 0 else None
        folder = mcomm.bcast(folder, root=0)
        target = Path(folder) / "mesh.msh"
    else:
        target = Path(path)
    stats = generate_msh(spec, target, order=1, comm=mcomm)
    mesh = Mesh.from_file(target, comm=pcomm, order=order, curve=curve, scale=scale)
    if folder is not None:
        mcomm.Barrier()
        if mcomm.rank == 0:
            shutil.rmtree(folder, ignore_errors=True)
    return mesh, stats


def scene_mesh(scene, comm=None, path: str | Path | None = None) -> tuple[Mesh, MeshStats]:
    """Return the mesh of a scene in units of ``a0`` (collective; see :func:`build_mesh`)."""
    return build_mesh(MeshSpec.from_scene(scene), comm, order=int(scene["mesh.order"]),
                      curve=scene_curve(scene), scale=scene_length_scale(scene), path=path)


def membrane_spec(spec: MeshSpec, elements: np.ndarray, center, scale: float = 1.0
                  ) -> tuple[MeshSpec, NodalCurve]:
    """``spec`` with its interface replaced by the membrane ``elements``.

    ``elements`` (ne, k+1, 2) are the curve elements in mesh units (counter-clockwise,
    consecutive; node order start, end, interior), ``center`` a point inside the capsule
    in mesh units; both are converted to the units of ``spec`` by ``scale``.  Returns the
    new spec and the :class:`NodalCurve` of the elements (units of ``spec``).
    """
    elements = np.asarray(elements, float) * scale
    c = np.asarray(center, float) * scale
    poly = PolygonSpec(center=(float(c[0]), float(c[1])),
                       points=tuple((float(x), float(y)) for x, y in elements[:, 0]))
    return replace(spec, interface=poly), NodalCurve(elements)


def remesh(spec: MeshSpec, elements: np.ndarray, center, comm=None, *, order: int = 3,
           scale: float = 1.0) -> Mesh:
    """Mesh ``spec`` anew around a membrane given by its curve elements (collective).

    The wall layers, the wall strip, the interface layers and the sizes of ``spec`` are
    kept; see :func:`membrane_spec` for the arguments.
    """
    new_spec, curve = membrane_spec(spec, elements, center, scale)
    mesh, _ = build_mesh(new_spec, comm, order=order, curve=curve, scale=scale)
    return mesh


class MeshFiles:
    """gmsh files of specs, written once per process and reused (collective).

    Parameters
    ----------
    prefix : str
        Name prefix of the temporary folder.
    """

    def __init__(self, prefix: str = "pcaps-meshes-"):
        self.prefix = prefix
        self._paths: dict = {}

    def mesh(self, spec: MeshSpec, comm=None, *, order: int = 3,
             curve: EllipseCurve | None = None, scale: float = 1.0) -> Mesh:
        """Return the mesh of ``spec``; gmsh runs only for a spec not seen before (collective)."""
        pcomm = petsc_comm(comm)
        mcomm = pcomm.tompi4py()
        key = (spec, mcomm.size)
        if key not in self._paths:
            folder = tempfile.mkdtemp(prefix=self.prefix) if mcomm.rank == 0 else None
            folder = mcomm.bcast(folder, root=0)
            path = Path(folder) / "mesh.msh"
            generate_msh(spec, path, order=1, comm=mcomm)
            self._paths[key] = path
        return Mesh.from_file(self._paths[key], comm=pcomm, order=order, curve=curve,
                              scale=scale)
