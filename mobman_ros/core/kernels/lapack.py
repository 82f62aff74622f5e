"""scipy's BLAS and LAPACK for the kernels, loaded without the rest of scipy.linalg.

numba binds the kernels' matrix products and LAPACK calls to scipy's ``cython_blas`` and ``cython_lapack``
extension modules. Importing them the usual way runs ``scipy.linalg``'s package first, and with it scipy's array
API layer, which clones numpy's namespace and so imports numpy.f2py and numpy.testing. The two extension modules
need none of that: they are loaded from scipy's own files under their own names. An import of them later
(``import scipy.linalg.cython_lapack``, ``from scipy.linalg import cython_lapack``) finds them; only their attributes
on a scipy.linalg imported afterwards are missing (``scipy.linalg.cython_lapack`` by attribute alone fails).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys

#: the modules numba imports by name (numba/_lapack.c, numba/np/linalg.py)
MODULES = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")


def load_scipy_lapack() -> None:
    """Put scipy's cython_blas and cython_lapack in ``sys.modules`` (a no-op once they are there).

    Loaded from the files the import system would find; a scipy laid out otherwise is imported the usual way.
    The gain, a cold command's or node's start-up: docs/fast-paths.md.
    """
    import scipy

    directory = os.path.join(os.path.dirname(scipy.__file__), "linalg")
    for name in MODULES:
        if name in sys.modules:
            continue
        found = None if "scipy.linalg" in sys.modules else importlib.machinery.PathFinder.find_spec(
            name.rpartition(".")[2], [directory])
        if found is None or not isinstance(found.loader, importlib.machinery.ExtensionFileLoader):
            importlib.import_module(name)
            continue
        spec = importlib.util.spec_from_file_location(name, found.origin)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
