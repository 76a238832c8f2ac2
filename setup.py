"""Build the pcaps Cython kernels against Debian's (or conda-forge's) PETSc.

Every extension is listed explicitly.  Build without isolation so that the system
petsc4py is used: ``pip install --no-build-isolation -e .``.
"""

import os

import numpy
import petsc4py
from Cython.Build import cythonize
from setuptools import Extension, setup

petsc_dir = petsc4py.get_config()["PETSC_DIR"]
petsc_arch = petsc4py.get_config().get("PETSC_ARCH", "") or ""


def _mpi_include_dirs():
    """Return OpenMPI's include directories (PETSc's headers include mpi.h)."""
    dirs = []
    for cand in ("/usr/lib/x86_64-linux-gnu/openmpi/include", "/usr/include/openmpi"):
        if os.path.isdir(cand):
            dirs.append(cand)
    try:
        import mpi4py

        dirs.append(mpi4py.get_include())
    except ImportError:
        pass
    return dirs


include_dirs = [
    numpy.get_include(),
    petsc4py.get_include(),
    os.path.join(petsc_dir, petsc_arch, "include"),
    os.path.join(petsc_dir, "include"),
    "csrc",
    *_mpi_include_dirs(),
]
library_dirs = [os.path.join(petsc_dir, petsc_arch, "lib"), os.path.join(petsc_dir, "lib")]
libraries = ["petsc_real"] if os.path.exists(os.path.join(petsc_dir, "lib", "libpetsc_real.so")) \
    else ["petsc"]

common = dict(
    include_dirs=include_dirs,
    library_dirs=library_dirs,
    runtime_library_dirs=library_dirs,
    libraries=libraries,
    extra_compile_args=["-O3", "-march=x86-64-v2", "-Wno-unused-function"],
    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
)

extensions = [
    Extension("pcaps._kernels.plex", ["csrc/plex.pyx"], depends=["csrc/petsc_api.pxd"], **common),
    Extension("pcaps._kernels.assembly", ["csrc/assembly.pyx"], depends=["csrc/petsc_api.pxd"],
              **common),
    Extension("pcaps._kernels.tetra", ["csrc/tetra.pyx"], **common),
]

setup(
    ext_modules=cythonize(
        extensions,
        include_path=["csrc", petsc4py.get_include()],
        compiler_directives={"language_level": 3, "warn.unused": False},
        build_dir="build/cython",
    ),
)
