"""The worker processes `hgjax run` draws the typical trials' pictures in."""

from hgjax.host.workers import Workers


def _blas_threads() -> list[int]:
    import numpy as np
    from threadpoolctl import threadpool_info

    np.linalg.svd(np.ones((64, 64)))  # BLAS and LAPACK loaded
    return [pool["num_threads"] for pool in threadpool_info()]


def test_workers_run_one_blas_thread_each():
    """N workers on N cores must not each start N BLAS threads (they thrash)."""
    with Workers(["numpy"], 2) as workers:
        threads = workers.submit(_blas_threads).result()
    assert threads and set(threads) == {1}, threads
