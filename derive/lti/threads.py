"""One BLAS thread for the small matrices of this project.

Every matrix the pipeline factorises, exponentiates or multiplies is small
(3 x 3 plants to about 20 x 20 interconnections).  A multi-threaded OpenBLAS
wakes its threads for each of them, and on a machine whose cores are busy
that makes each small product or matrix exponential up to 250 times dearer
in CPU time (measured: scipy's ``expm`` of a 4 x 4 matrix, 2.6 ms with two
threads against 0.01 ms with one).  :func:`single_blas_thread` limits BLAS to
one thread (threadpoolctl); :func:`limit_blas_threads` does it for the rest
of the process (the worker processes of :mod:`validate.parallel`).

References
----------
threadpoolctl, https://github.com/joblib/threadpoolctl (``threadpool_limits``).
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread", "limit_blas_threads"]


def single_blas_thread():
    """``with single_blas_thread(): ...``: one BLAS thread inside the block."""
    return threadpool_limits(limits=1, user_api="blas")


def limit_blas_threads():
    """One BLAS thread from now on in this process."""
    threadpool_limits(limits=1, user_api="blas")
