"""Benchmarks of pcaps (issue 6): assembly and solvers; the peers live in ``bench/``.

``run(name, comm, ...)`` runs the pcaps side of one benchmark and returns
``{"study": name, "machine": {...}, "cases": [...]}``; each case has ``name``, ``passed``
(True unless the benchmark itself failed) and its timings.  The comparison with DOLFINx
and scikit-fem, the 2-rank scaling and ``bench/RESULTS.md`` are the harness's
(``bench/harness.py``, ``make bench``).  Timings are never asserted in tests.
"""

from __future__ import annotations

from typing import Any

#: benchmark names accepted by :func:`run`
STUDIES = ("assembly", "solvers", "acoustics", "shear", "capsule", "pareto", "solvers3d")


def run(name: str, comm=None, quick: bool = False, **options: Any) -> dict:
    """Run the pcaps side of benchmark ``name`` (collective).

    Parameters
    ----------
    name : str
        One of :data:`STUDIES`.
    comm : petsc4py.PETSc.Comm, optional
        Communicator (default ``PETSc.COMM_WORLD``).
    quick : bool
        Tiny sizes (a smoke check of the harness, not a measurement).
    **options
        Passed to the ``run`` of :mod:`pcaps.benchmarks.assembly`, ``.solvers``,
        ``.acoustics``, ``.shear`` or ``.capsule`` (``sizes``, ``repeat``, ``mesh_dir``,
        ...).

    Returns
    -------
    dict
        ``{"study": name, "machine": {...}, "cases": [...]}``.
    """
    import importlib

    if name not in STUDIES:
        raise ValueError(f"unknown benchmark {name!r}; choose from {', '.join(STUDIES)}")
    mod = importlib.import_module(f"pcaps.benchmarks.{name}")
    if quick:
        options.setdefault("sizes", mod.QUICK_SIZES)
        if name == "assembly":
            options.setdefault("repeat", 1)
        if name == "shear":
            options.setdefault("t_end", 0.5)
    if name == "capsule":
        options.setdefault("whole_run", True)
        options.setdefault("sweep_phases", 4 if quick else 16)
        # the swinging capsule of the long runs: a tenth of a period quick, else one
        options.setdefault("long_end_s", 0.2 if quick else 2.0)
    return mod.run(comm, **options)
