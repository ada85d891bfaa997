"""The build's independent check evaluations on the machine's cores.

The served-steps map evaluates the truth loop at 12 steps, each an estimator design, a
zero-order hold and two dense eigenvalue solves of some 900 states; the steps share
nothing, and numpy's LAPACK calls release the GIL, so threads run them side by side.  The
design report does the same with the ladder's rungs, the two timing classes' margins, the
wing family's members and the noise trade-off's laws, filters and points.
Each evaluation is single-threaded and deterministic (BLAS_THREADS = 1 in the build), so
the results are the same bytes with any number of threads, in the same order.

SMARTWING_CHECK_THREADS = N sets the threads (1: in the calling thread); default
min(2, cores).
"""

from __future__ import annotations

import os

THREADS_ENV = "SMARTWING_CHECK_THREADS"


def check_threads() -> int:
    """Threads for the checks: $SMARTWING_CHECK_THREADS, else min(2, cores)."""
    v = os.environ.get(THREADS_ENV)
    if v:
        try:
            return max(1, int(v))
        except ValueError:
            pass
    return max(1, min(2, os.cpu_count() or 1))


def map_checks(fn, items) -> list:
    """[fn(x) for x in items], on check_threads() threads when there are several items."""
    items = list(items)
    n = min(check_threads(), len(items))
    if n <= 1:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(fn, items))
