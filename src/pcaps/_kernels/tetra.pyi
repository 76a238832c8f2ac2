# Type stub of the compiled tetrahedron kernels (csrc/tetra.pyx): all names are Any.
from typing import Any

def __getattr__(name: str) -> Any: ...
