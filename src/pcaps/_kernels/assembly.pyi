# Type stub of the compiled element kernels (csrc/assembly.pyx): all names are Any.
from typing import Any

def __getattr__(name: str) -> Any: ...
