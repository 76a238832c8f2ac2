"""Independent reference solutions computed by methods other than the finite-element model.

:mod:`pcaps.reference.bim` is a spectrally accurate 2-D boundary-integral solver for a
capsule with equal inner and outer viscosities in unbounded simple shear (Hooke's law
membrane, no bending, Stokes flow). It is the second method that issue 5 asks for, to
hold the finite-element capsule-in-shear results (paper section 4.1) to a number. It
uses numpy only and does not use MPI or PETSc.
"""
