"""BLAS thread pools sized for the dense matrices of the certificate (threadpoolctl).

The certificate's dense algebra is many factorisations of moderate matrices (eigenvalues, SVDs,
Cholesky solves of n x n with n up to a few thousand). On the 2-core machines optilc runs on,
OpenBLAS with two threads makes these *slower*, and much slower when the other core is busy:
measured under load (DESIGN.md, "Library facts"), a 99 x 99 SVD takes 120-170 ms with two
threads and 0.7 ms with one; a 471 x 471 SVD 790 ms against 59 ms, its general eigenvalues
4.8 s against 0.16 s; even a 1000 x 1000 SVD is faster on one thread (4.2 s against 0.23 s).
The threads only win on large level-3 products, which the certificate does not spend its time
in. So a dense computation on a matrix of order at most :data:`SINGLE_THREAD_LIMIT` runs with
one BLAS thread; larger ones keep the library's own pool.

numpy and scipy each load their own OpenBLAS (``numpy.libs`` and ``scipy.libs`` in the wheels);
one :class:`threadpoolctl.ThreadpoolController`, made after scipy.linalg is imported, limits
both.
"""

from __future__ import annotations

import contextlib
import functools

__all__ = ["SINGLE_THREAD_LIMIT", "blas_threads"]

#: Largest matrix order whose dense algebra runs on one BLAS thread (see the module docstring).
SINGLE_THREAD_LIMIT = 2048


def blas_threads(order: int):
    """Context that limits BLAS to one thread for dense algebra on matrices of order ``order``.

    Parameters
    ----------
    order : int
        The largest dimension of the matrices factorised inside the context.

    Returns
    -------
    context manager
        ``threadpoolctl.threadpool_limits(limits=1, user_api="blas")`` when
        ``order <= SINGLE_THREAD_LIMIT``, a no-op context otherwise (and when threadpoolctl
        cannot be imported: the computation is the same, only its speed differs).
        Entering it costs about 0.04 ms (the libraries are listed once per process).
    """
    if order > SINGLE_THREAD_LIMIT:
        return contextlib.nullcontext()
    controller = _controller()
    if controller is None:  # pragma: no cover - threadpoolctl is a dependency; speed only
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


@functools.cache
def _controller():
    """One threadpoolctl controller for the process (finding the libraries costs ~1-2 ms).

    Created after scipy.linalg is imported, so it holds numpy's and scipy's OpenBLAS; None
    when threadpoolctl cannot be imported.
    """
    try:
        import scipy.linalg  # noqa: F401  (load scipy's own OpenBLAS before the libraries are listed)
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover
        return None
    return ThreadpoolController()
