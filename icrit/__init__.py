"""icrit: dynamic brittle fracture with the Petrov-Morozov incubation-time criterion.

The package drives a finite-element backend one substep at a time, reads the
stresses back, evaluates the incubation-time criterion and rewrites which
coincident nodes are still tied.
"""

__version__ = "0.1.0"

import time as _time

#: ``time.perf_counter()`` when icrit was imported (the start-up clock where /proc is not there).
IMPORTED_AT = _time.perf_counter()


def _numba_cache_folder() -> None:
    """Give numba a writable cache folder when the installed package is read-only.

    numba caches compiled kernels beside their source (``__pycache__``) or in the user's
    cache folder; where neither can be written (a read-only install, a locked-down home) the
    decorators themselves fail at import ("no locator available"). Then the cache goes to a
    private folder under the temporary directory. ``NUMBA_CACHE_DIR`` set by the user wins.
    """
    import os
    import tempfile

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = os.path.dirname(os.path.abspath(__file__))
    for folder in (os.path.join(here, "__pycache__"), here):
        if os.path.isdir(folder) and os.access(folder, os.W_OK | os.X_OK):
            return
    home_cache = os.path.join(os.path.expanduser("~"), ".cache")
    if os.path.isdir(home_cache) and os.access(home_cache, os.W_OK | os.X_OK):
        return                                   # numba's user-wide locator takes it from here
    fallback = os.path.join(tempfile.gettempdir(), f"icrit-numba-cache-{os.getuid()}")
    try:
        os.makedirs(fallback, mode=0o700, exist_ok=True)
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = fallback


_numba_cache_folder()
