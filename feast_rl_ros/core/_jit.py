"""Optional numba acceleration for the per-step kernels.

The kernels in :mod:`feast_rl_ros.core` are written as plain Python loops over numpy arrays, a
subset that numba compiles to machine code.  With numba installed (the default install) each kernel
is compiled once and cached on disk; without it (``FEAST_NO_JIT=1`` or numba missing) the very same
functions run as ordinary Python, which is slow but exact, so the reference and the fast path are
one piece of code.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:  # pragma: no cover - exercised by whichever install runs the tests
    if os.environ.get("FEAST_NO_JIT"):
        raise ImportError("FEAST_NO_JIT set")
    from numba import njit as _njit

    JIT = True
except ImportError:  # pragma: no cover
    _njit = None
    JIT = False


def kernel(fn: F) -> F:
    """Compile ``fn`` with ``numba.njit(cache=True)`` when numba is available."""
    if _njit is None:
        return fn
    return _njit(cache=True, nogil=True)(fn)  # type: ignore[return-value]
