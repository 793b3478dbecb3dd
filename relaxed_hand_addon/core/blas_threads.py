"""Keeping NumPy's OpenBLAS to one thread while the hand's statics run.

The statics work on thousands of tiny (23 x 23 and smaller) stacked matrices.
OpenBLAS, as bundled with NumPy's wheels (and Blender's NumPy), wakes its own
thread pool for each of them: on two cores that burns a second core for
nothing, and next to the sampler's own worker threads (branches.run_in_threads)
the pools contend so badly that a build takes ten times longer (NumPy 1.26,
Blender 4.5).  :func:`single_threaded` sets the pool to one thread for the
duration of a computation and restores the caller's setting afterwards.
Where no OpenBLAS can be found (another BLAS) it does nothing.
"""

import contextlib
import ctypes
import functools
import glob
import os

# (get, set) symbol names of the OpenBLAS builds NumPy ships.
_SYMBOLS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


def _library_paths():
    import numpy

    here = os.path.dirname(numpy.__file__)
    patterns = [os.path.join(here, "..", "numpy.libs", "*openblas*"), os.path.join(here, ".libs", "*openblas*"),
                os.path.join(here, ".dylibs", "*openblas*")]
    return [p for pattern in patterns for p in glob.glob(pattern)]


@functools.lru_cache(maxsize=1)
def _controls():
    """((get, set), ...) ctypes functions of every OpenBLAS NumPy has loaded."""
    found = []
    for path in _library_paths():
        try:
            lib = ctypes.CDLL(path)  # already loaded by NumPy: the same handle
        except OSError:
            continue
        for get_name, set_name in _SYMBOLS:
            get, put = getattr(lib, get_name, None), getattr(lib, set_name, None)
            if get is not None and put is not None:
                get.restype = ctypes.c_int
                put.argtypes = [ctypes.c_int]
                found.append((get, put))
                break
    return tuple(found)


def blas_threads():
    """The OpenBLAS thread counts NumPy uses now (an empty list without OpenBLAS)."""
    return [get() for get, _ in _controls()]


@contextlib.contextmanager
def single_threaded():
    """Run the block with NumPy's OpenBLAS on one thread, then restore the caller's count
    (nesting is fine: an inner block restores the one thread it found)."""
    controls = _controls()
    saved = [get() for get, _ in controls]
    for _, put in controls:
        put(1)
    try:
        yield
    finally:
        for (_, put), n in zip(controls, saved):
            put(n)


def one_blas_thread(fn):
    """Decorator: ``fn`` runs inside :func:`single_threaded`."""
    @functools.wraps(fn)
    def run(*args, **kwargs):
        with single_threaded():
            return fn(*args, **kwargs)

    return run
