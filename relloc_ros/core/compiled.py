"""The one way this package compiles its loops with numba."""
from __future__ import annotations

from typing import Any, Callable, cast, TypeVar

import numba

F = TypeVar('F', bound=Callable[..., Any])


def jit(f: F) -> F:
    """Compile f with numba (nopython, cached on disk, without the GIL)."""
    return cast(F, numba.njit(cache=True, nogil=True)(f))
