"""``critique.threads``: one BLAS thread inside the fits, the caller's limits outside."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import critique.optimize
from critique.optimize import fit, fit_critiques
from critique.threads import blas_threads, one_blas_thread
from tests.helpers import random_critiques, random_trajectories


def blas_limits():
    return [(i["filepath"], i["num_threads"]) for i in threadpool_info()
            if i["user_api"] == "blas"]


@pytest.fixture
def two_threads():
    """BLAS at 2 threads where it can go there, so a missing limit shows.

    An OpenBLAS loaded while ``OPENBLAS_NUM_THREADS=1`` was set (the worker pool sets it
    for its children while it runs) stays at one thread whatever it is asked; at least one
    library must reach two, or the test could not see a missing limit.
    """
    with threadpool_limits(2, user_api="blas"):
        assert 2 in {n for _, n in blas_limits()}, blas_limits()
        yield


def test_fits_run_on_one_blas_thread_and_restore_the_callers_limits(two_threads, monkeypatch):
    rng = np.random.default_rng(0)
    T, C = random_trajectories(rng), random_critiques(rng)
    seen = []
    objective = critique.optimize.combined_objective

    def recording(*args, **kwargs):
        seen.append({n for _, n in blas_limits()})
        return objective(*args, **kwargs)

    monkeypatch.setattr(critique.optimize, "combined_objective", recording)
    before = blas_limits()
    fit(0.5, T, C, l2=0.1)
    assert seen and all(s == {1} for s in seen), seen
    assert blas_limits() == before
    fit_critiques(C, l2=0.1)
    assert blas_limits() == before


def test_the_limit_is_restored_when_the_block_raises(two_threads):
    before = blas_limits()
    with pytest.raises(RuntimeError), one_blas_thread():
        assert set(blas_threads()) == {1}
        raise RuntimeError("inside")
    assert blas_limits() == before


def test_a_library_that_refuses_its_limit_leaves_the_others_restored(monkeypatch):
    import critique.threads

    class Library:
        def __init__(self, n, fails=False):
            self.num_threads, self.fails = n, fails

        def set_num_threads(self, n):
            if self.fails:
                raise OSError("cannot set the limit")
            self.num_threads = n

    first, second = Library(4), Library(2, fails=True)

    class Controller:
        def __init__(self):
            self.lib_controllers = [first, second]

    monkeypatch.setattr(critique.threads, "_blas", Controller)
    with pytest.raises(OSError, match="cannot set"), one_blas_thread():
        pass
    assert (first.num_threads, second.num_threads) == (4, 2)
