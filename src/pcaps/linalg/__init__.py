"""Linear algebra apart from the physics: PETSc plumbing, factorizations, solver presets.

* :mod:`pcaps.linalg.core`: options prefixes and in-code defaults
  (:class:`~pcaps.linalg.core.OptionsManager`), :class:`~pcaps.linalg.core.ConvergenceError`,
  the MUMPS direct solver, object destruction and PETSc's garbage;
* :mod:`pcaps.linalg.factorization`: the :class:`~pcaps.linalg.factorization.Factorization`
  interface a problem keeps, :class:`~pcaps.linalg.factorization.LaggedLU`, MUMPS memory;
* :mod:`pcaps.linalg.condensed`: :class:`~pcaps.linalg.condensed.CondensedLU` (the DOFs
  that never change eliminated once) and ``layout_lu`` (which of the two a layout gets);
* :mod:`pcaps.linalg.presets`: the Stokes solver presets as data (no PETSc import);
* :mod:`pcaps.linalg.saddle_point`: the presets built, rigid-body modes.

:mod:`pcaps.solvers` gathers their public names in one namespace; the modules of the
physics import that.  This package's ``__init__`` imports nothing, so that
:mod:`pcaps.linalg.presets` can be read without starting PETSc.
"""
