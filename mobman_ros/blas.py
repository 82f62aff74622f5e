"""One BLAS thread per process, for commands, nodes and sweep workers.

The updates work on 20 x 20 matrices, where OpenBLAS's threads cost more
than they give (docs/fast-paths.md), and a sweep runs one worker per core
anyway.
"""

from __future__ import annotations


def one_blas_thread() -> None:
    """Limit numpy's and scipy's BLAS libraries to one thread (threadpoolctl).

    scipy's is a library of its own, loaded with scipy's cython_blas, and the compiled kernels' matrix products
    and LAPACK calls go through it (numba binds scipy's BLAS), so it is loaded here first: a limit reaches only
    the libraries loaded when it is set.
    """
    import importlib

    from threadpoolctl import threadpool_limits

    from .core.kernels.lapack import load_scipy_lapack

    importlib.import_module("numpy")  # loads numpy's BLAS
    load_scipy_lapack()
    threadpool_limits(1, user_api="blas")
