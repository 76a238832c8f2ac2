# cython: language_level=3
"""C declarations of the few PETSc functions the kernels call directly.

Kept apart from the kernels (``plex.pyx``, ``assembly.pyx``), as petsc4py keeps its
``*.pxi`` declarations apart from its wrappers.  PETSc 3.18's petsc4py wraps neither
``MatSetPreallocationCOO``/``MatSetValuesCOO`` nor the section offset queries we need in
a C loop, so they are declared here.
"""

from petsc4py.PETSc cimport PetscDM, PetscMat, PetscSection


cdef extern from "petsc.h" nogil:
    ctypedef int PetscErrorCode
    # The C type is taken from petsc.h; Cython's idea of it only matters for buffers.
    # pcaps checks at import that sizeof(PetscInt) == 4 (Debian's real 32-bit build).
    ctypedef int PetscInt
    ctypedef double PetscScalar
    ctypedef long PetscCount

    ctypedef enum InsertMode:
        INSERT_VALUES
        ADD_VALUES

    PetscErrorCode MatSetPreallocationCOO(PetscMat, PetscCount, PetscInt[], PetscInt[])
    PetscErrorCode MatSetValuesCOO(PetscMat, const PetscScalar[], InsertMode)

    PetscErrorCode DMPlexGetCone(PetscDM, PetscInt, const PetscInt **)
    PetscErrorCode DMPlexGetConeSize(PetscDM, PetscInt, PetscInt *)

    PetscErrorCode PetscSectionSetDof(PetscSection, PetscInt, PetscInt)
    PetscErrorCode PetscSectionSetFieldDof(PetscSection, PetscInt, PetscInt, PetscInt)
    PetscErrorCode PetscSectionGetOffset(PetscSection, PetscInt, PetscInt *)
    PetscErrorCode PetscSectionGetFieldOffset(PetscSection, PetscInt, PetscInt, PetscInt *)
    PetscErrorCode PetscSectionGetDof(PetscSection, PetscInt, PetscInt *)
