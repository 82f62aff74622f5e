"""The one compilation setting of every kernel."""

from numba import njit

from .lapack import load_scipy_lapack

load_scipy_lapack()  # before numba's first kernel, which imports the two modules by name

#: cached next to the source (or in numba's user cache when that is read-only), GIL released
jit = njit(cache=True, nogil=True)
