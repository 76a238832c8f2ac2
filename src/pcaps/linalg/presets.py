"""The linear solvers of the Stokes / streaming saddle point ``(v, p)``, as data.

One table, :data:`STOKES_PRESETS`, of the option sets that the scene key
``solver.stokes`` chooses from (the scene schema imports its names from here) and that
:func:`pcaps.linalg.saddle_point.stokes_solver` builds; iteration tables in
``docs/results/streaming_solvers.json``.  This module does not import PETSc, so that a
scene is validated before PETSc starts.

* ``"lu"``: MUMPS LU of the whole system (pressure levels pinned);
* ``"schur"``: FGMRES (rtol 1e-12) + ``PCFIELDSPLIT`` Schur, upper factorization, the
  Schur complement preconditioned by the pressure mass scaled by ``-1/mu`` of each phase
  (docs/design.md 3), applied by LU; the velocity block by LU;
* ``"schur-krylov"``: the same with the velocity block solved by CG (rtol 1e-6)
  preconditioned by BoomerAMG (GAMG where PETSc has no hypre), since one AMG cycle is not
  enough for P3 elements: BoomerAMG with its defaults (Falgout coarsening, classical
  interpolation) beat HMIS/ext+i (2x fewer inner iterations) and GAMG with the
  rigid-body near null space (3x) on the wall-graded anisotropic scene meshes; rtol 1e-4
  instead of 1e-6 costs 1.5x outer iterations there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType


@dataclass(frozen=True)
class StokesPreset:
    """One linear solver of the saddle point.

    Attributes
    ----------
    name : str
        The value of ``solver.stokes``.
    summary : str
        One line for the scene documentation.
    direct : bool
        One LU of the whole system (constrained pressure levels pinned), no field split.
    velocity : mapping
        Options of the velocity block (``fieldsplit_v_``) of a field split.
    velocity_amg : bool
        The velocity block is preconditioned by AMG (the options of :data:`AMG`, or
        :data:`AMG_FALLBACK` where PETSc has no hypre): rigid-body modes are set as its
        near null space, and its inner iterations are counted.
    """

    name: str
    summary: str
    direct: bool
    velocity: Mapping[str, str] = field(default_factory=dict)
    velocity_amg: bool = False


#: the options of the pressure (Schur complement) block of a field split
PRESSURE_BLOCK: Mapping[str, str] = MappingProxyType(
    {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"})
#: the velocity block's AMG, and its fallback where PETSc has no hypre
AMG: Mapping[str, str] = MappingProxyType({"pc_type": "hypre", "pc_hypre_type": "boomeramg"})
AMG_FALLBACK: Mapping[str, str] = MappingProxyType({"pc_type": "gamg"})

#: the presets by name (module docstring)
STOKES_PRESETS: Mapping[str, StokesPreset] = MappingProxyType({p.name: p for p in (
    StokesPreset("lu", "MUMPS LU of the whole system", direct=True),
    StokesPreset("schur", "FGMRES + field-split Schur, both blocks by LU", direct=False,
                 velocity={"ksp_type": "preonly", "pc_type": "lu",
                           "pc_factor_mat_solver_type": "mumps"}),
    StokesPreset("schur-krylov", "FGMRES + field-split Schur, the velocity block by CG + "
                 "AMG", direct=False,
                 velocity={"ksp_type": "cg", "ksp_rtol": "1e-6", "ksp_atol": "1e-50",
                           "ksp_max_it": "500", "ksp_norm_type": "unpreconditioned"},
                 velocity_amg=True),
)})


def stokes_preset(name: str) -> StokesPreset:
    """Return the preset ``name``; ``ValueError`` naming the allowed ones otherwise."""
    try:
        return STOKES_PRESETS[name]
    except KeyError:
        raise ValueError(f"Stokes solver preset must be one of {', '.join(STOKES_PRESETS)}, "
                         f"got {name!r}") from None
