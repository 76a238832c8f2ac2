# Type stub of the compiled DMPlex kernels (csrc/plex.pyx): all names are Any.
from typing import Any

def __getattr__(name: str) -> Any: ...
