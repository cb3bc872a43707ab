"""Executors: run independent tasks in-process, in a local process pool, or on a Dask cluster.

One interface (:class:`Executor`) for every parallel run (denied-area Monte Carlo, quadrotor flights, campaigns):

* :class:`InProcessExecutor` - the calling process, one task after the other;
* :class:`PoolExecutor` - a local pool of worker processes on ``loky`` (joblib's executor: fresh
  interpreters that never re-run the caller's ``__main__``, cloudpickle, a dead worker reported as a
  broken pool; one BLAS/OpenMP thread per worker, Ctrl-C handled by the parent only);
* :class:`DaskExecutor` - ``distributed``: a scheduler address (``tcp://HOST:PORT``, the workers must
  have the same ``twostage`` installed) or ``"local"`` to start a ``LocalCluster`` of ``N`` worker
  processes with one thread each.  Dask is optional (``pip install 'twostage[dask]'``).

``Executor.map_unordered(fn, items)`` yields ``fn(item)`` for every item *as the results arrive*
(completion order).  ``fn`` and the items must be picklable (cloudpickle: a function of the caller's
``__main__`` is sent by value).  Stopping early (``break``, Ctrl-C) cancels the queued tasks.  When an
item fails (``fn`` raised, or a Dask worker died running it), ``on_error(item, exc)`` gives the value
to yield instead; without ``on_error`` the exception propagates.  A dead process-pool worker cannot be
attributed to an item and always raises :class:`ExecutorError` (one line with the exit codes).

Executors are context managers; :meth:`Executor.close` waits for the running tasks and shuts the pool /
client / cluster down, :meth:`Executor.terminate` stops at once (Ctrl-C); both are idempotent.

:func:`run_tasks` runs ``fn(state, item)`` with per-worker state (:class:`Setup`): the state is
pickled once in this process and travels with the tasks (bytes, never a start-up pipe), and each
worker builds it on its first task; an exception of the build is the task's exception, raised here
as it would be in-process.  :func:`make_executor` picks an executor from ``workers`` / ``scheduler``.
"""
from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import sys
import threading
from typing import Any, Callable, Iterable, Iterator

from twostage.errors import ConfigError

__all__ = ["Executor", "ExecutorError", "InProcessExecutor", "PoolExecutor", "DaskExecutor", "make_executor",
           "KINDS", "THREAD_ENV", "Setup", "Interrupted", "run_tasks"]

#: Executor kinds accepted by :func:`make_executor`.
KINDS = ("inprocess", "pool", "dask")
#: Environment variables set to 1 in pool workers only (one BLAS/OpenMP thread per process; the Dask
#: nanny does the same by default).
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_END = object()


class ExecutorError(RuntimeError):
    """The execution machinery failed (a worker process died, the scheduler went away).

    From :func:`run_tasks`: ``results`` (``{index: result}``) holds the tasks finished before.  A study
    or Monte Carlo that re-raises it sets ``partial`` to its own result over that finished work (marked
    partial) and ``what`` to what it holds (e.g. ``"3 finished trial(s)"``)."""

    results: dict = {}
    partial: Any = None
    what: str = ""


class Executor:
    """Base class: ``map_unordered``, ``close``, ``describe``; ``kind`` and ``workers`` (parallel slots)."""

    kind = "base"

    def __init__(self) -> None:
        self.workers = 1
        self._closed = False

    # -- interface
    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any], *, window: int | None = None,
                      on_error: Callable[[Any, BaseException], Any] | None = None) -> Iterator[Any]:
        raise NotImplementedError  # pragma: no cover

    def close(self) -> None:
        """Wait for the running tasks, then release the workers."""
        self._closed = True

    def terminate(self) -> None:
        """Stop now (Ctrl-C): drop the queued and running tasks."""
        self.close()

    def describe(self) -> str:
        return self.label

    @property
    def label(self) -> str:
        """Short name for rows and reports, e.g. ``pool(2)``."""
        return f"{self.kind}({self.workers})"

    # -- helpers
    def _check_open(self) -> None:
        if self._closed:
            raise ExecutorError(f"{self.label}: the executor is closed")

    def _window(self, window: int | None) -> int:
        w = 2 * max(1, self.workers) if window is None else int(window)
        if w < 1:
            raise ConfigError(f"window: must be >= 1, got {w}")
        return w

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


# ============================================================================ in-process
class InProcessExecutor(Executor):
    """Runs every task in the calling process, in order (the reference for reproducibility)."""

    kind = "inprocess"

    @property
    def label(self) -> str:
        return "inprocess"

    def describe(self) -> str:
        return "in-process (1 worker)"

    def map_unordered(self, fn, items, *, window=None, on_error=None):
        self._check_open()
        for item in items:
            try:
                res = fn(item)
            except Exception as exc:
                if on_error is None:
                    raise
                res = on_error(item, exc)
            yield res


# ============================================================================ process pool
def _worker_init() -> None:
    """Start of a pool worker (no arguments: nothing large crosses a pipe at start-up).

    Ctrl-C belongs to the parent (it kills the workers); a worker also dies with its parent
    (Linux ``PR_SET_PDEATHSIG``; elsewhere the pool's idle timeout ends it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)          # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        pass


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread while worker processes are started: they inherit the blocked
    signal from birth (a Ctrl-C in their start-up prints no traceback; the initializer then ignores
    it), and a Ctrl-C meanwhile is delivered here when the block ends, not lost."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _death_message(label: str, exc: BaseException) -> str:
    """One line for a pool whose worker died (loky's message carries the exit codes)."""
    found = re.search(r"exit codes of the workers are (\{[^}]*\})", str(exc))
    codes = f" (exit codes {found.group(1)})" if found else ""
    return (f"{label}: a worker process died{codes}: killed (e.g. by the out-of-memory killer) or crashed; "
            "the tasks in flight are lost")


class PoolExecutor(Executor):
    """A local process pool of ``workers`` processes on :class:`loky.ProcessPoolExecutor`.

    loky starts each worker as a fresh interpreter (no state inherited, the caller's ``__main__`` is
    never re-run: an unguarded script, ``python -``, ``python -c`` and notebooks work), pickles with
    cloudpickle, reports a dead worker as a broken pool (:class:`ExecutorError` here, never a hang)
    and kills its workers on :meth:`terminate`.  The workers get one BLAS/OpenMP thread each
    (:data:`THREAD_ENV`, set in the workers only) and ignore Ctrl-C.  ``mp_context``: only
    ``"loky"`` (``fork`` is unsafe with threads; ``spawn``/``forkserver`` lose the guarantees above).
    """

    kind = "pool"
    #: Seconds an idle worker waits for work before it exits (a backstop for a vanished parent).
    IDLE_TIMEOUT = 300

    def __init__(self, workers: int | None = None, *, mp_context: str = "loky"):
        super().__init__()
        import loky

        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise ConfigError(f"workers: must be at least 1, got {workers}")
        if mp_context != "loky":
            raise ConfigError(f"mp_context: only 'loky' is supported (fresh interpreters that never re-run the "
                              f"caller's __main__), got {mp_context!r}")
        self.workers = workers
        self.mp_context = mp_context
        self._pool = loky.ProcessPoolExecutor(max_workers=workers, context=loky.backend.get_context("loky"),
                                              initializer=_worker_init, timeout=self.IDLE_TIMEOUT,
                                              env={k: "1" for k in THREAD_ENV})
        self._started = False

    def describe(self) -> str:
        return f"process pool ({self.workers} worker process{'es' if self.workers != 1 else ''}, loky)"

    def _submit(self, fn, item):
        from concurrent.futures.process import BrokenProcessPool

        try:
            if self._started:
                return self._pool.submit(fn, item)
            with _sigint_blocked():                   # the first submit starts the workers
                fut = self._pool.submit(fn, item)
            self._started = True
            return fut
        except BrokenProcessPool as exc:
            raise ExecutorError(_death_message(self.label, exc)) from None

    def map_unordered(self, fn, items, *, window=None, on_error=None):
        """Every item is submitted at once; loky keeps all but a few in this process and reports a
        dead worker as a broken pool.  When the consumer stops early the queued tasks are cancelled;
        a Ctrl-C while waiting terminates the pool (:meth:`terminate`)."""
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        self._check_open()
        pending = {self._submit(fn, item): item for item in items}
        try:
            for fut in as_completed(list(pending)):
                item = pending.pop(fut)
                try:
                    res = fut.result()
                except BrokenProcessPool as exc:
                    raise ExecutorError(_death_message(self.label, exc)) from None
                except Exception as exc:
                    if on_error is None:
                        raise
                    res = on_error(item, exc)
                yield res
        except KeyboardInterrupt:
            self.terminate()
            raise
        finally:
            if not self._closed:
                # (not before terminate(): loky's kill_workers shutdown fails on a cancelled future)
                for fut in pending:
                    fut.cancel()

    def terminate(self) -> None:
        """Stop now: the queued tasks are cancelled and the workers killed (loky), running tasks dropped."""
        if self._closed:
            return
        self._closed = True
        self._pool.shutdown(wait=True, kill_workers=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._pool.shutdown(wait=True)


# ============================================================================ Dask
def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ConfigError("scheduler: Dask is not installed (pip install 'twostage[dask]', i.e. "
                          "dask[distributed])") from None
    return distributed


class DaskExecutor(Executor):
    """Tasks on a Dask ``distributed`` cluster.

    ``scheduler``: ``"local"`` (start a ``LocalCluster(n_workers=workers, threads_per_worker=1,
    processes=True)`` on 127.0.0.1, no dashboard), an address (``tcp://HOST:PORT``; ``workers`` must
    then be None: the cluster's workers are used), or an existing ``distributed.Client`` (not closed
    by :meth:`close`).  ``workers`` reports the total worker threads.  Each worker thread should be a
    process of its own (``--nthreads 1`` for ``dask worker``): CasADi calls hold the GIL, and
    :mod:`twostage.campaign.run` keeps one solver cache per thread.
    """

    kind = "dask"
    #: Seconds to wait for a remote scheduler before giving up.
    CONNECT_TIMEOUT = 20.0

    def __init__(self, scheduler: Any = "local", workers: int | None = None, *, connect_timeout: float | None = None):
        super().__init__()
        distributed = _import_distributed()
        self._cluster = None
        self._own_client = True
        self.scheduler = scheduler
        if isinstance(scheduler, distributed.Client):
            if workers is not None:
                raise ConfigError("workers: not with an existing Dask client (its workers are used)")
            self._client = scheduler
            self._own_client = False
            self.address = str(scheduler.scheduler.address)
        elif scheduler == "local":
            n = (os.cpu_count() or 1) if workers is None else int(workers)
            if n < 1:
                raise ConfigError(f"workers: must be at least 1, got {n}")
            self._cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                     host="127.0.0.1", dashboard_address=None,
                                                     silence_logs=logging.ERROR)
            self._client = distributed.Client(self._cluster)
            self._client.wait_for_workers(n, timeout=120)
            self.address = "local"
        else:
            if not isinstance(scheduler, str) or not scheduler.strip() or any(c.isspace() for c in scheduler):
                raise ConfigError(f"scheduler: must be 'local' or a scheduler address such as tcp://HOST:8786, "
                                  f"got {scheduler!r}")
            if workers is not None:
                raise ConfigError(f"workers: not with scheduler={scheduler} (the cluster's workers are used; "
                                  "workers=N applies to scheduler=local)")
            try:
                self._client = distributed.Client(scheduler, timeout=connect_timeout or self.CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError(f"scheduler: cannot connect to {scheduler}: {' '.join(str(exc).split())}") \
                    from None
            self.address = scheduler
        self.workers = self._count_threads()

    def _count_threads(self) -> int:
        try:
            return max(1, int(sum(self._client.nthreads().values())))
        except Exception:  # pragma: no cover - scheduler gone
            return 1

    @property
    def client(self):
        return self._client

    @property
    def label(self) -> str:
        return f"dask-{'local' if self.address == 'local' else 'remote'}({self.workers})"

    def describe(self) -> str:
        n = self._count_threads()
        where = "LocalCluster" if self.address == "local" else self.address
        return f"Dask {where} ({n} worker thread{'s' if n != 1 else ''})"

    def map_unordered(self, fn, items, *, window=None, on_error=None):
        self._check_open()
        distributed = _import_distributed()
        self.workers = self._count_threads()
        it = iter(items)
        pending: dict = {}
        ac = distributed.as_completed()

        def submit() -> bool:
            item = next(it, _END)
            if item is _END:
                return False
            fut = self._client.submit(fn, item, pure=False)
            pending[fut.key] = (fut, item)
            ac.add(fut)
            return True

        try:
            for _ in range(self._window(window)):
                if not submit():
                    break
            for fut in ac:
                _, item = pending.pop(fut.key)
                try:
                    res = fut.result()
                except Exception as exc:        # includes KilledWorker (the task's worker died repeatedly)
                    if on_error is None:
                        raise
                    res = on_error(item, exc)
                fut.release()
                submit()
                yield res
        finally:
            left = [f for f, _ in pending.values()]
            if left:
                try:
                    self._client.cancel(left)
                except Exception:  # pragma: no cover - client already closing
                    pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._own_client:
                self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


# ============================================================================ factory
def make_executor(kind: str | None = None, workers: int | None = None, scheduler: Any = None) -> Executor:
    """An executor from ``workers`` / ``scheduler`` settings (the command line's ``--workers`` /
    ``--scheduler``).

    Parameters
    ----------
    kind : {"inprocess", "pool", "dask"}, optional
        None: automatic (a ``scheduler`` -> Dask; ``workers == 1`` -> in-process; otherwise a process
        pool).
    workers : int, optional
        Processes of the pool / the LocalCluster (default ``os.cpu_count()``).
    scheduler : str or distributed.Client, optional
        Dask: ``"local"`` (default for ``kind="dask"``), an address ``tcp://HOST:PORT`` or a client.

    Returns
    -------
    Executor
        A context manager; ``map_unordered(fn, items)`` yields results as they arrive.
    """
    if workers is not None:
        if isinstance(workers, bool) or int(workers) != workers:
            raise ConfigError(f"workers: must be an integer, got {workers!r}")
        workers = int(workers)
        if workers < 1:
            raise ConfigError(f"workers: must be at least 1, got {workers}")
    if kind is None:
        kind = "dask" if scheduler is not None else "inprocess" if workers == 1 else "pool"
    if kind not in KINDS:
        raise ConfigError(f"executor: must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind != "dask" and scheduler is not None:
        raise ConfigError(f"scheduler: only for the Dask executor, not {kind}")
    if kind == "inprocess":
        if workers not in (None, 1):
            raise ConfigError(f"workers: the in-process executor has 1 worker, got {workers}")
        return InProcessExecutor()
    if kind == "pool":
        return PoolExecutor(workers)
    return DaskExecutor("local" if scheduler is None else scheduler, workers)


# ============================================================================ tasks with per-worker state
_STATE: dict[str, Any] = {}
_TOKENS = iter(range(1 << 62))
#: States kept per worker process (a long-lived worker serves several runs).
STATES_KEPT = 4


class Setup:
    """Per-worker state built once per process: ``build()`` calls ``fn(*args)``.

    ``fn`` and ``args`` must be picklable (cloudpickle: also a function of the caller's ``__main__``).
    The state (e.g. a problem with its solvers built) is what :func:`run_tasks` passes to the task
    function as its first argument. ``token`` identifies it in a worker's cache.
    """

    def __init__(self, fn: Callable[..., Any], *args: Any):
        self.fn, self.args = fn, args
        self.token = f"{os.getpid()}-{next(_TOKENS)}-{id(self)}"

    def build(self) -> Any:
        return self.fn(*self.args)


class _Packed:
    """A :class:`Setup` pickled once in the caller: every task carries these bytes, a worker unpickles
    and builds them on its first task of the run."""

    def __init__(self, setup: Setup):
        import cloudpickle

        self.token = setup.token
        self.blob = cloudpickle.dumps(setup)

    def build(self) -> Any:
        import pickle

        return pickle.loads(self.blob).build()


class _Failed:
    """A state whose build raised: its later tasks raise the same exception."""

    def __init__(self, exc: BaseException):
        self.exc = exc


def _state(setup: "Setup | _Packed | None") -> Any:
    if setup is None:
        return None
    if setup.token not in _STATE:
        while len(_STATE) >= STATES_KEPT:
            _STATE.pop(next(iter(_STATE)))
        try:
            _STATE[setup.token] = setup.build()
        except Exception as exc:
            _STATE[setup.token] = _Failed(exc)
    state = _STATE[setup.token]
    if isinstance(state, _Failed):
        raise state.exc
    return state


def _call(payload: tuple) -> tuple:
    """Worker side of :func:`run_tasks`: ``(index, fn(state, item))``."""
    fn, setup, index, item = payload
    return index, fn(_state(setup), item)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_tasks`. ``results``: ``{index: result}`` of the tasks finished before it
    (worker processes ignore SIGINT and are killed; queued and running tasks are dropped)."""

    def __init__(self, results: dict, total: int):
        super().__init__(f"interrupted after {len(results)} of {total} tasks")
        self.results, self.total = results, total


def run_tasks(fn: Callable[[Any, Any], Any], items: Iterable[Any], *, setup: Setup | None = None,
              executor: Executor | None = None, workers: int | None = 1, scheduler: Any = None,
              progress: Callable[[int, int, Any], Any] | None = None) -> list:
    """``[fn(state, item) for item in items]`` on an executor, with ``state = setup.build()`` once per worker.

    Parameters
    ----------
    fn : callable
        Picklable ``fn(state, item) -> result``; ``state`` is None without ``setup``.
    items : iterable
        The tasks' inputs (picklable); their order is the order of the returned list.
    setup : Setup, optional
        Per-worker state, built once in each worker process on its first task (in this process when
        in-process). An exception of the build is raised here, as the task's.
    executor : Executor, optional
        Use this executor (not closed here). Default: one from ``workers``/``scheduler`` through
        :func:`make_executor`, closed at the end (``workers=1``: in this process).
    workers, scheduler : optional
        As for :func:`make_executor`.
    progress : callable, optional
        ``progress(done, total, result)`` after every finished task (in completion order).

    Returns
    -------
    list
        The results in the order of ``items`` (the same for any executor and worker count).

    Raises
    ------
    Interrupted
        On Ctrl-C (also one raised by ``progress``), with the results finished so far; an executor
        made here is terminated (its workers killed).
    ExecutorError
        A worker process died (one line); ``results`` holds the tasks finished before.
    """
    items = list(items)
    total = len(items)
    own = executor is None
    if own:
        if workers is not None and scheduler is None and int(workers) > 1:
            workers = min(int(workers), max(1, total))
        executor = make_executor(workers=workers, scheduler=scheduler)
    sent = setup if setup is None or isinstance(executor, InProcessExecutor) else _Packed(setup)
    done: dict[int, Any] = {}
    try:
        payloads = ((fn, sent, i, item) for i, item in enumerate(items))
        for index, result in executor.map_unordered(_call, payloads):
            done[index] = result
            if progress is not None:
                progress(len(done), total, result)
    except KeyboardInterrupt:
        if own:
            executor.terminate()
        raise Interrupted(dict(sorted(done.items())), total) from None
    except ExecutorError as exc:
        exc.results = dict(sorted(done.items()))
        raise
    finally:
        if own:
            executor.close()
        if setup is not None:
            _STATE.pop(setup.token, None)     # the in-process state of this run
    return [done[i] for i in range(total)]
