"""Per-clip host stages of refinement in worker processes.

Preprocessing, input metrics and imitation selection (resampling, forward kinematics, MPJPE,
metrics) are numpy work of a few milliseconds per clip, done one clip at a time: for 1,000 ten-second
clips they took 24 s against 5.5 s of GPU simulation (H100, ``benchmarks/RESULTS.md``). They are
independent per clip, so a :class:`ClipPool` spreads them over processes.

Workers are started with ``spawn`` (a fork would copy the parent's CUDA state, which a child may not
use) and import only numpy, Warp and this package; they load compiled kernels from Warp's kernel cache
on disk. Starting them costs about a second, so small inputs run in this process.

On CPU the same processes also simulate refine's batches (``refine.simulate``): Warp runs a CPU kernel on one
core, so batches in parallel processes use the machine's other cores. Each holds an env of ``--batch``
worlds, so the memory of the simulation grows with the number of workers. On a cold kernel cache every
worker compiles the simulation's kernels itself (the parent builds no env on that path).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time

AUTO_MIN_CLIPS = 256
"""with ``workers=None``, fewer clips than this run in this process (worker start-up would dominate)"""
AUTO_MAX_WORKERS = 8
CPU_SPLIT_MIN_MOTION_S = 300.0
"""with ``workers=None`` on CPU, batches run in processes of their own only from this much motion (seconds) on: it
simulates for about a minute on one core (about 6.5 ms a world-step at 30 Hz with the bundled policy's 3 substeps),
against a few seconds to start a worker"""


def auto_workers(clip_count: int, requested: int | None, device: str = "cuda", batch: int | None = None,
                 motion_s: float = 0.0) -> int:
    """Processes for ``clip_count`` clips: ``requested`` when given (>= 1); else, on ``device`` "cpu" with
    ``batch`` given, at least two batches of it and ``motion_s`` (the clips' total duration, seconds) at least
    ``CPU_SPLIT_MIN_MOTION_S``, min(CPUs, ``AUTO_MAX_WORKERS``, batches) (each simulates its batches on a core of
    its own); else 1 below ``AUTO_MIN_CLIPS`` clips and otherwise min(CPUs, ``AUTO_MAX_WORKERS``)."""
    if requested is not None:
        if int(requested) < 1:
            raise ValueError(f"workers must be >= 1, got {requested}")
        return int(requested)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    batches = math.ceil(clip_count / batch) if batch else 0
    if str(device) == "cpu" and batches >= 2 and motion_s >= CPU_SPLIT_MIN_MOTION_S:
        return max(1, min(cpus, AUTO_MAX_WORKERS, batches))
    if clip_count < AUTO_MIN_CLIPS:
        return 1
    return max(1, min(cpus, AUTO_MAX_WORKERS))


class ClipPool:
    """``workers`` processes (1: none, work runs in this process) for several :meth:`map` calls; a
    context manager. One pool serves both refine stages, so the processes start once."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._pool = None

    def __enter__(self):
        if self.workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_init_worker)
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    @property
    def started(self) -> bool:
        """Whether the pool can run its work: entered (its processes exist), or with one worker (none needed)."""
        return self.workers <= 1 or self._pool is not None

    def map(self, fn, items, progress=None) -> list:
        """``[fn(*item) for item in items]`` in order.

        Args:
            fn: a module-level function (picklable), called with each item's tuple.
            items: a list of argument tuples.
            progress: optional ``fn()`` called once per finished item.
        """
        return self.submit(fn, items).result(progress)

    def timed_map(self, fn, items, progress=None) -> tuple[list, float]:
        """:meth:`map` and the seconds its calls of ``fn`` took, summed over the items in whichever process ran them
        (``PendingMap.compute_s``): beside the stage's wall time it tells the work from the pool's overhead."""
        pending = self.submit(fn, items)
        return pending.result(progress), pending.compute_s

    def submit(self, fn, items) -> "PendingMap":
        """:meth:`map` started now and collected later with ``PendingMap.result``: with worker processes they work
        on it meanwhile (refine computes the input metrics while this process simulates); without, it runs in
        this process when the result is asked for."""
        if self._pool is None or len(items) <= 1:
            return PendingMap(fn, items, None, self.workers)
        chunk = max(1, len(items) // (4 * self.workers))
        # Executor.map submits every chunk at once; the iterator only collects
        return PendingMap(fn, items, self._pool.map(_call, [(fn, item) for item in items], chunksize=chunk), self.workers)


class PendingMap:
    """A :meth:`ClipPool.submit` in flight; :meth:`result` once."""

    def __init__(self, fn, items, results, workers: int):
        self._fn, self._items, self._results, self._workers = fn, items, results, workers
        self.compute_s = 0.0
        """after :meth:`result`: the seconds the calls of ``fn`` took, summed over the items (wall seconds of each
        call in the process that ran it; without worker processes, in this one)"""

    def result(self, progress=None) -> list:
        """The results in order (blocking until the last); ``progress()`` is called once per item collected."""
        tick = progress or (lambda: None)
        out = []
        if self._results is None:
            for item in self._items:
                result, seconds = _call((self._fn, item))
                out.append(result)
                self.compute_s += seconds
                tick()
            return out
        from concurrent.futures.process import BrokenProcessPool

        from morph_warp.errors import InputError

        try:
            for result, seconds in self._results:
                out.append(result)
                self.compute_s += seconds
                tick()
        except BrokenProcessPool:
            raise InputError("--workers", f"a worker process of {self._workers} died (killed for memory?); "
                                          "try fewer --workers or a smaller --batch") from None
        return out


def _init_worker() -> None:
    import atexit

    from morph_warp.kernels.runtime import init_warp

    init_warp()
    # Registered last, so it runs first at the worker's exit: it skips the interpreter's teardown, which after a
    # simulation (hundreds of loaded Warp modules) took 3 s a process on CPU. A worker holds no files or streams
    # of its own, and the pool has received every result before it tells the workers to stop.
    atexit.register(os._exit, 0)


def _call(job):
    """(``fn(*item)``, its wall seconds) for ``job`` = (fn, item)."""
    fn, item = job
    t = time.perf_counter()
    result = fn(*item)
    return result, time.perf_counter() - t
