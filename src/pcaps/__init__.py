"""pcaps: a PETSc finite-element solver for capsules in acoustofluidic cavities."""

__version__ = "0.1.0"
