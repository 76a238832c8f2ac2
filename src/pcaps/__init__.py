"""pcaps: a PETSc finite-element solver for capsules in acoustofluidic cavities.

The Python entry points are those of the command line::

    import pcaps
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(["time.end_s=0.01"])
    summary = pcaps.run(scene, "runs/s")

(``run`` and ``Scene`` are imported on first use, so that ``pcaps.cli`` can hand the
PETSc options of the command line to ``petsc4py.init`` before PETSc starts.)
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


def __getattr__(name: str) -> Any:
    if name == "run":
        from pcaps.runner import run

        return run
    if name == "Scene":
        from pcaps.scene import Scene

        return Scene
    raise AttributeError(f"module 'pcaps' has no attribute {name!r}")
