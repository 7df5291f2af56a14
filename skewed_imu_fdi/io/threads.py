"""One BLAS thread for the package's executables.

The engine's matrices are small (at most a few hundred rows): OpenBLAS's threads cost
more to wake than they save, and on a machine with few cores they fight the node's own
thread and each other (docs/performance.md, 'BLAS threads'). The nodes, ``replay`` and
every Monte Carlo worker call :func:`one_blas_thread` at start; the library itself leaves
a program's BLAS as the program set it. ``OPENBLAS_NUM_THREADS`` set in the environment
is respected.
"""

from __future__ import annotations

import os
from typing import Any

from threadpoolctl import threadpool_limits

#: the limiter in force (kept: it holds the limits until the process ends)
_LIMITS: list[Any] = []


def one_blas_thread() -> None:
    """Limit every BLAS library loaded in this process (numpy's and scipy's OpenBLAS) to
    one thread, unless OPENBLAS_NUM_THREADS says otherwise; once per process."""
    if _LIMITS or os.environ.get("OPENBLAS_NUM_THREADS"):
        return
    import numpy  # noqa: F401  (load the BLAS libraries first: the limit is set on those loaded)
    import scipy.linalg  # noqa: F401

    _LIMITS.append(threadpool_limits(limits=1, user_api="blas"))
