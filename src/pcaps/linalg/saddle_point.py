"""Solvers of the Stokes / streaming saddle point: the presets built, rigid-body modes."""

from __future__ import annotations

from petsc4py import PETSc

from pcaps.linalg.core import OptionsManager, destroy, direct_solver
from pcaps.linalg.presets import AMG, AMG_FALLBACK, PRESSURE_BLOCK, stokes_preset


def stokes_solver(matrix: PETSc.Mat, preset: str, prefix: str, comm,
                  is_v: PETSc.IS | None = None, is_p: PETSc.IS | None = None,
                  schur_pre: PETSc.Mat | None = None, nullspace: PETSc.NullSpace | None = None,
                  near_nullspace: PETSc.NullSpace | None = None,
                  rtol: float = 1e-12) -> PETSc.KSP:
    """Build (and set up) the KSP of a preset of :data:`~pcaps.linalg.presets.STOKES_PRESETS`.

    Collective.

    Parameters
    ----------
    matrix : PETSc.Mat
        The constrained saddle-point matrix (constrained rows are identity rows).
    preset : str
        A name of :data:`~pcaps.linalg.presets.STOKES_PRESETS`.
    prefix : str
        Options prefix; the splits are ``<prefix>fieldsplit_v_`` and ``..._p_``.
    comm : PETSc.Comm
        Communicator.
    is_v, is_p : PETSc.IS
        Velocity (block size 2) and pressure index sets (Schur presets).
    schur_pre : PETSc.Mat
        The pressure block that preconditions the Schur complement, ``-M_p / mu``.
    nullspace : PETSc.NullSpace, optional
        Pressure levels left free by the constraints (set on ``matrix``).
    near_nullspace : PETSc.NullSpace, optional
        Rigid-body modes on the velocity index set (``schur-krylov``: AMG).
    rtol : float
        Relative tolerance of the outer FGMRES.
    """
    chosen = stokes_preset(preset)
    if chosen.direct:
        return direct_solver(matrix, prefix, comm)
    assert is_v is not None and is_p is not None and schur_pre is not None
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(matrix)
    ksp.setType("fgmres")
    ksp.setTolerances(rtol=rtol, atol=1e-50, max_it=1000)
    ksp.setGMRESRestart(200)
    if nullspace is not None:
        matrix.setNullSpace(nullspace)
    if near_nullspace is not None:
        is_v.compose("nearnullspace", near_nullspace)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    pc.setFieldSplitIS(("v", is_v), ("p", is_p))
    pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
    pc.setFieldSplitSchurFactType(PETSc.PC.SchurFactType.UPPER)
    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, schur_pre)
    velocity = dict(chosen.velocity)
    if chosen.velocity_amg:
        velocity.update(AMG if PETSc.Sys.hasExternalPackage("hypre") else AMG_FALLBACK)
    defaults = {f"fieldsplit_v_{k}": v for k, v in velocity.items()}
    defaults.update({f"fieldsplit_p_{k}": v for k, v in PRESSURE_BLOCK.items()})
    # the sub-solvers read their options at KSPSetUp
    with OptionsManager(prefix, defaults).inserted():
        ksp.setFromOptions()
        ksp.setUp()
    return ksp

def rigid_body_modes(layout, field: str, node_coords, center, is_v: PETSc.IS
                     ) -> PETSc.NullSpace:
    """Rigid-body modes ``(1, 0), (0, 1), (-y, x)`` of a 2-D vector field on ``is_v``.

    Collective.  ``node_coords`` (nc, nn, 2) are the field's node positions per cell,
    ``center`` the rotation pole; the orthonormalized modes are restricted to the index
    set ``is_v`` (to be composed on it as ``"nearnullspace"`` for smoothed-aggregation
    AMG of the velocity block).
    """
    import numpy as np

    fld = layout.fields[field]
    xn = np.asarray(node_coords)
    nn = xn.shape[1]
    coords = np.zeros((layout.local_size, 2))
    comp = np.zeros(layout.local_size, dtype=int)
    dofs = fld.cell_local.reshape(-1, nn, 2)
    for c in range(2):
        coords[dofs[..., c].ravel()] = xn.reshape(-1, 2)
        comp[dofs[..., c].ravel()] = c
    x = coords - np.asarray(center)
    modes = [(comp == 0).astype(float), (comp == 1).astype(float),
             np.where(comp == 0, -x[:, 1], x[:, 0])]
    vecs = []
    for m in modes:
        full = layout.create_vec()
        full.zeroEntries()
        layout.local_to_global_insert(m, full)
        sub = full.getSubVector(is_v)
        vec = sub.copy()
        full.restoreSubVector(is_v, sub)
        full.destroy()
        vecs.append(vec)
    # orthonormalize (MatNullSpaceCreate wants orthonormal vectors)
    for i, v in enumerate(vecs):
        for w in vecs[:i]:
            v.axpy(-v.dot(w), w)
        v.normalize()
    out = PETSc.NullSpace().create(vectors=vecs, comm=layout.mesh.comm)
    destroy(*vecs)
    return out
