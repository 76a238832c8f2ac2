"""Tetrahedral gmsh meshes of 3-D verification domains, written on rank 0 (collective).

:func:`ball_msh` meshes the ball ``|x - c| <= R`` with a uniform size (volume ``Cell
Sets`` tag 1, sphere ``Face Sets`` tag :data:`SPHERE_TAG`); :func:`ball_mesh` returns it
as an isoparametric :class:`~pcaps.mesh.tetra.TetMesh` whose P2/P3 nodes on the sphere
lie on it.  The files go to a temporary folder, one per call.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from pcaps.mesh.tetra import TetMesh

#: ``Face Sets`` tag of the sphere of a ball mesh
SPHERE_TAG = 7


def ball_msh(path: str | Path, size: float, radius: float = 1.0,
             centre=(0.0, 0.0, 0.0)) -> Path:
    """Write a gmsh 2.2 file of a ball meshed with tetrahedra of ``size`` (serial)."""
    import gmsh

    path = Path(path)
    gmsh.initialize(readConfigFiles=False)
    try:
        opt = gmsh.option
        opt.setNumber("General.Terminal", 0)
        opt.setNumber("General.NumThreads", 1)
        opt.setNumber("Mesh.RandomSeed", 1)
        opt.setNumber("Mesh.MeshSizeMin", size)
        opt.setNumber("Mesh.MeshSizeMax", size)
        opt.setNumber("Mesh.MeshSizeFromCurvature", 0)
        opt.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.model.add("ball")
        vol = gmsh.model.occ.addSphere(*centre, radius)
        gmsh.model.occ.synchronize()
        surfaces = [t for _, t in gmsh.model.getBoundary([(3, vol)])]
        gmsh.model.addPhysicalGroup(3, [vol], 1)
        gmsh.model.addPhysicalGroup(2, surfaces, SPHERE_TAG)
        gmsh.model.mesh.generate(3)
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return path


def ball_mesh(size: float, comm=None, order: int = 2, radius: float = 1.0) -> TetMesh:
    """Isoparametric tetrahedral mesh of the ball of ``radius`` about the origin (collective)."""
    from petsc4py import PETSc

    pcomm = PETSc.COMM_WORLD if comm is None else comm
    mcomm = pcomm.tompi4py()
    path = None
    if mcomm.rank == 0:
        path = ball_msh(Path(tempfile.mkdtemp(prefix="pcaps-ball-")) / "ball.msh", size,
                        radius)
    path = mcomm.bcast(path, root=0)
    mesh = TetMesh.from_file(path, comm=pcomm, order=order,
                             spheres={SPHERE_TAG: ((0.0, 0.0, 0.0), radius)})
    mcomm.barrier()
    if mcomm.rank == 0:
        path.unlink()
        path.parent.rmdir()
    return mesh
