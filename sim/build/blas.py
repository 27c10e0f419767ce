"""numpy and scipy linear algebra on one thread.

OpenBLAS wakes a thread per core for a big enough call, and its threads then spin for a while
waiting for the next one. On a 2-core machine the spinning thread takes the core the serial step
loop runs on: the steps after a wall's build and settling (an eigensolve, a conjugate-gradient
solve) ran 20 % slower. The few solves a build makes are fast on one thread.
"""
from threadpoolctl import threadpool_limits


def one_blas_thread():
    """A context in which BLAS calls run on the calling thread only."""
    return threadpool_limits(limits=1, user_api="blas")
