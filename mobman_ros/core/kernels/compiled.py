"""The one compilation setting of every kernel."""

from numba import njit

#: cached next to the source (or in numba's user cache when that is read-only), GIL released
jit = njit(cache=True, nogil=True)
