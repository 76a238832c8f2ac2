"""pcaps: a PETSc finite-element solver for capsules in acoustofluidic cavities."""

__version__ = "0.1.0"


class RunStopped(RuntimeError):
    """A run stopped before its end with its state saved (``pcaps run`` exits with 3)."""
