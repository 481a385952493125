"""Worker processes that start fast: forked from a server that imported their modules once.

`picture_workers()` gives the ones the end of `hgjax run` draws in: the typical trials'
pictures (`seeing.write_typical`), then the report's figures
(`analysis.report.write_report`). This module imports nothing heavy, so the command can
start the workers first and let their imports run beside its own start-up, compile and
trials; by the pictures, they cost nothing to start.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor

MIN_CORES = 2
"""`picture_workers` starts worker processes on machines of at least this many cores."""
REPORT_CORES = 8
"""`report_workers` starts worker processes for the report alone on machines of at least
this many cores: on the 2-core CPU their imports, beside the compile, cost the study's
cold start more than they saved its report (PERFORMANCE.md v19); on a GPU's 16-core
host, whose trials leave the cores idle, they cut the report (v23). Between the two,
not measured."""


ONE_THREAD = 1
"""BLAS/OpenMP threads of a worker process (`threadpoolctl`). N workers on N cores each
starting N threads of their own thrash: on the 2-core CPU the serial reference on 2
processes ran 15.6 trials/s with the default threads, 22.4 with one each; the study's
statistics took 1.9 s with the default threads, 1.0 s with one, in a single process; and
with one thread they are the same bits on every machine."""


class Workers:
    """A pool of processes forked from a server that has imported `modules`.

    No worker pays those imports (MuJoCo, pandas and matplotlib for the pictures), and
    the server's own import runs while the caller goes on; the caller's own, once it
    waits outside Python (`import_here`). Each worker has `ONE_THREAD`, ignores
    Ctrl-C (the caller gets it; `close` stops them) and exits with its caller, even one
    killed outright. As with any `multiprocessing` pool, each worker imports the
    caller's main module, which must run nothing on import (`if __name__ ==
    "__main__":`); `hgjax`'s command does.
    """

    def __init__(self, modules: list[str], processes: int | None = None):
        self.processes = processes or os.cpu_count() or 1
        context = multiprocessing.get_context("forkserver")
        # The server exits with its caller even while it imports (`orphan_exit`, which
        # this process must not import: it arms a timer); it learns the caller's pid
        # from the environment it inherits.
        os.environ["HGJAX_CALLER_PID"] = str(os.getpid())  # orphan_exit.CALLER
        context.set_forkserver_preload(["hgjax.host.orphan_exit", *modules])
        self._pool = ProcessPoolExecutor(self.processes, mp_context=context, initializer=_start)
        self.modules = list(modules)
        # The server now, in a thread: starting the workers waits for its imports.
        threading.Thread(target=self._launch, daemon=True).start()

    def import_here(self) -> None:
        """Import the workers' modules in this process too, each in a thread of its own:
        the caller uses them once the workers are done. Call it as this process starts
        to wait outside Python (`hgjax run`: as XLA compiles its program), since a thread
        importing beside Python work shares the interpreter's lock with it and slows it."""
        for name in self.modules:
            threading.Thread(target=importlib.import_module, args=(name,), daemon=True).start()

    def _launch(self) -> None:
        # Starts the server, and one worker once it is up. A pool whose start method is
        # not fork starts the others at the jobs, one where none is idle: here at the
        # report, whose jobs wait for them. Starting all 16 earlier on an H100's host,
        # one job each (PERFORMANCE.md v26), cut the study's report from 0.89-0.95 s to
        # 0.46-0.63, but their starts (0.08-0.13 s of CPU each, on the 2-core CPU)
        # slowed whatever ran beside them by about as much: at the pool's start the
        # lowering, at XLA's compile the compile, as the trials started the trials
        # (XLA:GPU's host launches their loop); the wall the same.
        with contextlib.suppress(RuntimeError):  # closed before its workers were up
            self._pool.submit(int)

    def submit(self, fn, *args) -> Future:
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def picture_workers() -> Workers | None:
    """`Workers` for the end of `hgjax run`: the typical trials' pictures
    (`seeing.write_typical`), then the report's figures (`write_report`), as many as the
    cores; None (both drawn one after another, in the caller) on a machine of fewer than
    `MIN_CORES`. For the report alone, `report_workers`."""
    cores = os.cpu_count() or 1
    return Workers(["hgjax.seeing", *_statistics(cores)], cores) if cores >= MIN_CORES else None


def report_workers() -> Workers | None:
    """`Workers` for the report's figures alone (`hgjax run --no-pictures`), as many as
    the cores, on a machine of at least `REPORT_CORES`; else None (drawn in the caller)."""
    cores = os.cpu_count() or 1
    modules = ["hgjax.analysis.figures", *_statistics(cores)]
    return Workers(modules, cores) if cores >= REPORT_CORES else None


def computes_statistics(processes: int) -> bool:
    """Whether `processes` workers compute the report's statistics too, not only its
    figures (`write_report`): at least `REPORT_CORES` of them, a GPU's host."""
    return processes >= REPORT_CORES


def _statistics(cores: int) -> list[str]:
    """The statistics' modules, for workers of a machine of `cores` that computes the
    report's statistics in them (`computes_statistics`), so that they import SciPy's and
    statsmodels' once, in their server, beside the trials."""
    return ["hgjax.analysis.stats", "hgjax.analysis.study"] if computes_statistics(cores) else []


def one_thread() -> None:
    """Limit this process's BLAS and OpenMP pools to `ONE_THREAD` from now on."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(ONE_THREAD)


def _start() -> None:
    """A worker has `ONE_THREAD`, ignores Ctrl-C and exits when its caller does (a pool's
    worker would otherwise wait for jobs forever after a caller killed outright)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    one_thread()
    caller = multiprocessing.parent_process()
    if caller is not None:
        threading.Thread(target=_exit_with, args=(caller.sentinel,), daemon=True).start()


def _exit_with(sentinel: int) -> None:
    multiprocessing.connection.wait([sentinel])
    os._exit(1)
