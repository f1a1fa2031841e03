"""Work that can outgrow one process: split it into independent chunks and map them over an executor.

An executor is anything with ``map(function, *iterables)`` returning the
results in order: ``None`` (this process), a ``concurrent.futures`` process
pool, or ``DaskExecutor`` around a ``dask.distributed`` client. Every chunk is
computed the same way wherever it runs, so results do not depend on where
(tests compare a Dask ``LocalCluster`` and a process pool with this process).
"""

from __future__ import annotations

import functools

import numpy as np


class DaskExecutor:
    """Runs ``map`` on a Dask distributed cluster (``dask.distributed.Client``). Each task first loads the user
    effects this process loaded (their files' contents travel with it: a worker's file system is its own)."""

    def __init__(self, client):
        from ..specs.plugins import loaded_effect_files

        self.client = client
        self.effect_files = loaded_effect_files()

    def _task(self, function):
        return functools.partial(_with_user_effects, self.effect_files, function)

    def map(self, function, *iterables):
        futures = self.client.map(self._task(function), *iterables, pure=False)
        return self.client.gather(futures)

    def each_as_done(self, function, items: list, done) -> list:
        """``function(item)`` for each item, in order; ``done(result)`` hears of each as it finishes."""
        from distributed import as_completed

        futures = self.client.map(self._task(function), items, pure=False)
        for future in as_completed(futures):
            done(future.result())
        return self.client.gather(futures)


def _with_user_effects(effect_files, function, *arguments):
    from ..specs.plugins import load_effect_files

    load_effect_files(effect_files)
    return function(*arguments)


def run_each_as_done(function, items: list, executor=None, done=None) -> list:
    """``function(item)`` for each item, in order, on ``executor`` (module docstring; a ``concurrent.futures``
    pool or a ``DaskExecutor``); ``done(result)`` hears of each as it finishes."""
    done = done or (lambda result: None)
    if executor is None:
        results = []
        for item in items:
            results.append(function(item))
            done(results[-1])
        return results
    if isinstance(executor, DaskExecutor):
        return executor.each_as_done(function, items, done)
    from concurrent.futures import as_completed

    futures = [executor.submit(function, item) for item in items]
    for future in as_completed(futures):
        done(future.result())
    return [future.result() for future in futures]


def run_map(function, argument_lists: list[list], executor=None) -> list:
    """``function(*arguments)`` for each row of ``argument_lists`` (one list per argument), in order."""
    if executor is None:
        return [function(*arguments) for arguments in zip(*argument_lists)]
    return list(executor.map(function, *argument_lists))


def chunks_of(count: int, executor=None, per_chunk: int = 256) -> list[slice]:
    """Slices that split ``count`` items into chunks: one in this process, else about ``per_chunk`` each."""
    if executor is None or count <= per_chunk:
        return [slice(0, count)]
    edges = np.linspace(0, count, int(np.ceil(count / per_chunk)) + 1).astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


@functools.lru_cache(maxsize=1)
def _blas_pools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()  # made at the first call, when numpy's and scipy's BLAS are loaded


def one_blas_thread(function):
    """Decorator: ``function`` runs with BLAS on one thread (forked workers inherit it).

    Cannula's parallel work runs in processes (``--workers``); the BLAS
    products of its fits are small, and a BLAS thread pool only spins
    between them: diagnosing 100 configurations took 74 s of CPU with
    OpenBLAS on two threads and 59 s on one, in the same wall-clock time.
    """

    @functools.wraps(function)
    def limited(*args, **kwargs):
        with _blas_pools().limit(limits=1, user_api="blas"):
            return function(*args, **kwargs)

    return limited
