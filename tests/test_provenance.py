"""The provenance table names the BLAS a process loaded (every timing depends on it)."""

import pytest

from pcaps.provenance import blas_library

MAPS_LINE = "7f2c4a000000-7f2c4a200000 r-xp 00000000 08:01 1234  {}\n"


@pytest.mark.parametrize("path, kind", [
    ("/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0", "reference BLAS"),
    ("/opt/intel/oneapi/mkl/lib/libmkl_rt.so.2", "Intel MKL"),
    ("/usr/lib/x86_64-linux-gnu/blis-openmp/libblas.so.3", "BLIS"),
    ("/usr/lib/x86_64-linux-gnu/atlas/libblas.so.3", "ATLAS"),
])
def test_blas_library_names_the_kind_from_the_memory_map(tmp_path, path, kind):
    """Each kind is recognized by its path; a map without a BLAS gives "unknown"."""
    maps = tmp_path / "maps"
    maps.write_text(MAPS_LINE.format("/usr/lib/x86_64-linux-gnu/libc.so.6")
                    + MAPS_LINE.format(path) + "7f2c4a400000-7f2c4a401000 rw-p 0 0 0\n")
    assert blas_library(str(maps)) == f"{kind} ({path})"
    maps.write_text(MAPS_LINE.format("/usr/lib/x86_64-linux-gnu/libc.so.6"))
    assert blas_library(str(maps)) == "unknown"
    assert blas_library(str(tmp_path / "absent")) == "unknown"


def test_blas_library_of_this_process_is_found():
    """With numpy and PETSc loaded, this process has a BLAS; OpenBLAS names its build."""
    import numpy  # noqa: F401 - loads the BLAS
    from petsc4py import PETSc  # noqa: F401

    name = blas_library()
    assert name != "unknown"
    if "openblas" in name.lower():
        assert name.startswith("OpenBLAS 0.")
