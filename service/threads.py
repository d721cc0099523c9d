"""One thread per numeric library in the service's worker processes.

Imports nothing but ``os``: the worker command calls :func:`limit_threads`
before anything imports numpy.
"""

from __future__ import annotations

import os

#: Thread pools of the numeric libraries, one thread each in a worker process: the
#: service runs one job per process and core, and two BLAS threads per process on
#: two cores made two parallel jobs 30 % slower each (1.83 s alone, 2.35-2.46 s side
#: by side; 1.84-1.87 s with one thread each). A setting the operator made is kept.
THREAD_LIMITS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads() -> None:
    """One thread per numeric library in processes started from now on (unless set)."""
    for name in THREAD_LIMITS:
        os.environ.setdefault(name, "1")
