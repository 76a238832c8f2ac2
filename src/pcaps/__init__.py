"""pcaps: a PETSc finite-element solver for capsules in acoustofluidic cavities.

The Python entry points are those of the command line::

    import pcaps
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides({"time.end_s": 0.01})
    run = pcaps.run(scene, "runs/s")      # a pcaps.Run: the summary, and the outputs
    run.observables.D, run.timeseries()   # attribute access; a pandas DataFrame
    again = pcaps.open("runs/s")          # a finished, interrupted or sweep folder

``run``, ``Scene``, ``open``, ``Run`` and ``SweepResults`` are imported on first use (so
that ``pcaps.cli`` can hand the PETSc options of the command line to ``petsc4py.init``
before PETSc starts); ``dir(pcaps)`` and completion list them.
"""

from typing import Any

__version__ = "0.1.0"


class RunStopped(RuntimeError):
    """A run stopped before its end with its state saved (``pcaps run`` exits with 3)."""


class RunInterrupted(RunStopped):
    """A run ended by SIGINT or SIGTERM with its state saved (exit status 128 + signal).

    Parameters
    ----------
    message : str
        What happened and how to continue.
    signum : int
        The signal received.
    """

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = int(signum)


#: the public names imported on first use: name -> module
_LAZY = {"run": "pcaps.runner", "Scene": "pcaps.scene", "open": "pcaps.results",
         "Run": "pcaps.results", "SweepResults": "pcaps.results"}
__all__ = ["RunInterrupted", "RunStopped", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pcaps' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(({*globals()} - {"Any"}) | {*_LAZY})
