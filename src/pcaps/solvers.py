"""The solver layer in one namespace: the public names of :mod:`pcaps.linalg`.

Options prefixes and defaults, :class:`ConvergenceError` and the MUMPS direct solver
(:mod:`pcaps.linalg.core`); the factorizations a problem keeps while its matrix changes,
:class:`LaggedLU` and :class:`CondensedLU` behind one :class:`Factorization` interface
(:mod:`pcaps.linalg.factorization`, :mod:`pcaps.linalg.condensed`); the Stokes solver
presets as data, :data:`STOKES_PRESETS` (:mod:`pcaps.linalg.presets`), built by
:func:`stokes_solver` (:mod:`pcaps.linalg.saddle_point`).  Read those modules for the
details; this one only re-exports.
"""

from pcaps.linalg.condensed import CONDENSE_BLOCK, CondensedLU, layout_lu
from pcaps.linalg.core import (
    ConvergenceError,
    OptionsManager,
    collect_garbage,
    destroy,
    direct_solver,
    prefix,
    reason_name,
    solve,
)
from pcaps.linalg.factorization import (
    JUMP_RETRY,
    JUMP_RETRY_MAX,
    MUMPS_MEMORY,
    Factorization,
    LaggedLU,
    SolveCounters,
    invalidate,
    mumps_memory,
)
from pcaps.linalg.presets import STOKES_PRESETS, StokesPreset, stokes_preset
from pcaps.linalg.saddle_point import rigid_body_modes, stokes_solver

__all__ = ["CONDENSE_BLOCK", "JUMP_RETRY", "JUMP_RETRY_MAX", "MUMPS_MEMORY", "STOKES_PRESETS",
           "CondensedLU", "ConvergenceError", "Factorization", "LaggedLU", "OptionsManager",
           "SolveCounters", "StokesPreset", "collect_garbage", "destroy", "direct_solver",
           "invalidate", "layout_lu", "mumps_memory", "prefix", "reason_name",
           "rigid_body_modes", "solve", "stokes_preset", "stokes_solver"]
