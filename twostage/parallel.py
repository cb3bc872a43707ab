"""Executors: run independent tasks in-process, in a local process pool, or on a Dask cluster.

One interface (:class:`Executor`) for every parallel run (denied-area Monte Carlo, quadrotor flights, campaigns):

* :class:`InProcessExecutor` - the calling process, one task after the other;
* :class:`PoolExecutor` - a local ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` start method,
  one BLAS/OpenMP thread per worker, Ctrl-C handled by the parent only);
* :class:`DaskExecutor` - ``distributed``: a scheduler address (``tcp://HOST:PORT``, the workers must
  have the same ``twostage`` installed) or ``"local"`` to start a ``LocalCluster`` of ``N`` worker
  processes with one thread each.  Dask is optional (``pip install 'twostage[dask]'``).

``Executor.map_unordered(fn, items)`` yields ``fn(item)`` for every item *as the results arrive*
(completion order).  ``fn`` must be a module-level (picklable) function and the items picklable.  At
most ``window`` tasks are in flight (default: twice the number of parallel slots), so a long item
iterator is consumed lazily and stopping early (``break``, Ctrl-C) cancels the queued ones.  When an
item fails (``fn`` raised, or a Dask worker died running it), ``on_error(item, exc)`` gives the value
to yield instead; without ``on_error`` the exception propagates.  A dead process-pool worker
(``BrokenProcessPool``) cannot be attributed to an item and always raises :class:`ExecutorError`.

Executors are context managers; :meth:`Executor.close` shuts the pool / client / cluster down and
is idempotent.  Per-process state (e.g. solvers built once per worker) is the task function's
business: a module-level cache in the task's module lives as long as the worker process does
(:mod:`twostage.campaign.run` does that).

:func:`make_executor` picks one from command-line style settings (``--workers N``,
``--scheduler local|ADDRESS``).
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterable, Iterator

from twostage.errors import ConfigError

__all__ = ["Executor", "ExecutorError", "InProcessExecutor", "PoolExecutor", "DaskExecutor", "make_executor",
           "KINDS", "THREAD_ENV", "Setup", "Interrupted", "run_tasks"]

#: Executor kinds accepted by :func:`make_executor`.
KINDS = ("inprocess", "pool", "dask")
#: Environment variables set to 1 for pool workers (one BLAS/OpenMP thread per process; the Dask
#: nanny does the same by default).
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_END = object()


class ExecutorError(RuntimeError):
    """The execution machinery failed (a worker process died, the scheduler went away)."""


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
        self._closed = True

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
def _pool_worker_init(parent: int, setup: "Setup | None" = None) -> None:
    """Pool workers ignore Ctrl-C (the parent catches it, cancels the queue and shuts the pool down)
    and exit when the parent dies without shutting them down (SIGKILL, OOM killer): they would
    otherwise wait for work forever. ``setup`` (a :class:`Setup`) builds the per-worker state once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if setup is not None:
        _STATE[setup.token] = setup.build()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="twostage-parent-watch", daemon=True).start()


class PoolExecutor(Executor):
    """A local process pool of ``workers`` processes (``spawn``: no state is inherited)."""

    kind = "pool"

    def __init__(self, workers: int | None = None, *, mp_context: str = "spawn", setup: Any = None):
        super().__init__()
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise ConfigError(f"--workers: must be at least 1, got {workers}")
        if mp_context not in ("spawn", "fork", "forkserver"):
            raise ConfigError(f"mp_context: must be 'spawn', 'fork' or 'forkserver', got {mp_context!r}")
        self.workers = workers
        self.mp_context = mp_context
        # workers are started on demand by submit(), so the variables stay set until close()
        self._saved_env = {k: os.environ.get(k) for k in THREAD_ENV}
        for k in THREAD_ENV:
            os.environ[k] = "1"
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(mp_context),
                                         initializer=_pool_worker_init, initargs=(os.getpid(), setup))

    def describe(self) -> str:
        return f"process pool ({self.workers} worker process{'es' if self.workers != 1 else ''}, {self.mp_context})"

    def map_unordered(self, fn, items, *, window=None, on_error=None):
        self._check_open()
        it = iter(items)
        pending: dict = {}

        def submit() -> bool:
            item = next(it, _END)
            if item is _END:
                return False
            try:
                pending[self._pool.submit(fn, item)] = item
            except BrokenProcessPool as exc:
                raise ExecutorError(f"{self.label}: a worker process died ({exc})") from None
            return True

        try:
            for _ in range(self._window(window)):
                if not submit():
                    break
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in done:
                    item = pending.pop(fut)
                    try:
                        res = fut.result()
                    except BrokenProcessPool as exc:
                        raise ExecutorError(f"{self.label}: a worker process died ({exc or 'killed'}); "
                                            "the tasks in flight are lost") from None
                    except Exception as exc:
                        if on_error is None:
                            raise
                        res = on_error(item, exc)
                    submit()                    # refill before handing the result over
                    yield res
        finally:
            for fut in pending:
                fut.cancel()

    def terminate(self) -> None:
        """Stop now: cancel the queue and kill the worker processes (the running tasks are dropped)."""
        procs = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            try:
                proc.terminate()
            except Exception:  # noqa: BLE001 - already gone
                pass
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._pool.shutdown(wait=True, cancel_futures=True)
        finally:
            for k, val in self._saved_env.items():
                if val is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = val


# ============================================================================ Dask
def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ConfigError("--scheduler: Dask is not installed (pip install 'twostage[dask]', i.e. "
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
                raise ConfigError("--workers: not with an existing Dask client (its workers are used)")
            self._client = scheduler
            self._own_client = False
            self.address = str(scheduler.scheduler.address)
        elif scheduler == "local":
            n = (os.cpu_count() or 1) if workers is None else int(workers)
            if n < 1:
                raise ConfigError(f"--workers: must be at least 1, got {n}")
            self._cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                     host="127.0.0.1", dashboard_address=None,
                                                     silence_logs=logging.ERROR)
            self._client = distributed.Client(self._cluster)
            self._client.wait_for_workers(n, timeout=120)
            self.address = "local"
        else:
            if not isinstance(scheduler, str) or not scheduler.strip() or any(c.isspace() for c in scheduler):
                raise ConfigError(f"--scheduler: must be 'local' or a scheduler address such as tcp://HOST:8786, "
                                  f"got {scheduler!r}")
            if workers is not None:
                raise ConfigError(f"--workers: not with --scheduler {scheduler} (the cluster's workers are used; "
                                  "--workers N applies to --scheduler local)")
            try:
                self._client = distributed.Client(scheduler, timeout=connect_timeout or self.CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError(f"--scheduler: cannot connect to {scheduler}: {' '.join(str(exc).split())}") \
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
def make_executor(kind: str | None = None, workers: int | None = None, scheduler: Any = None, *,
                  setup: "Setup | None" = None) -> Executor:
    """An executor from command-line style settings.

    Parameters
    ----------
    kind : {"inprocess", "pool", "dask"}, optional
        None: automatic (a ``scheduler`` -> Dask; ``workers == 1`` -> in-process; otherwise a process
        pool).
    workers : int, optional
        Processes of the pool / the LocalCluster (default ``os.cpu_count()``).
    scheduler : str or distributed.Client, optional
        Dask: ``"local"`` (default for ``kind="dask"``), an address ``tcp://HOST:PORT`` or a client.
    setup : Setup, optional
        State a process pool builds once in every worker when it starts (:func:`run_tasks`).

    Returns
    -------
    Executor
        A context manager; ``map_unordered(fn, items)`` yields results as they arrive.
    """
    if workers is not None:
        if isinstance(workers, bool) or int(workers) != workers:
            raise ConfigError(f"--workers: must be an integer, got {workers!r}")
        workers = int(workers)
        if workers < 1:
            raise ConfigError(f"--workers: must be at least 1, got {workers}")
    if kind is None:
        kind = "dask" if scheduler is not None else "inprocess" if workers == 1 else "pool"
    if kind not in KINDS:
        raise ConfigError(f"executor: must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind != "dask" and scheduler is not None:
        raise ConfigError(f"--scheduler: only for the Dask executor, not {kind}")
    if kind == "inprocess":
        if workers not in (None, 1):
            raise ConfigError(f"--workers: the in-process executor has 1 worker, got {workers}")
        return InProcessExecutor()
    if kind == "pool":
        return PoolExecutor(workers, setup=setup)
    return DaskExecutor("local" if scheduler is None else scheduler, workers)



# ============================================================================ tasks with per-worker state
_STATE: dict[str, Any] = {}
_TOKENS = iter(range(1 << 62))


class Setup:
    """Per-worker state built once per process: ``build()`` calls ``fn(*args)``.

    ``fn`` and ``args`` must be picklable (a module-level function, a class, a ``functools.partial``).
    The state (e.g. a problem with its solvers built) is what :func:`run_tasks` passes to the task
    function as its first argument. ``token`` identifies it in a worker's cache.
    """

    def __init__(self, fn: Callable[..., Any], *args: Any):
        self.fn, self.args = fn, args
        self.token = f"{os.getpid()}-{next(_TOKENS)}-{id(self)}"

    def build(self) -> Any:
        return self.fn(*self.args)


class _Built:
    """Stands for a :class:`Setup` that the pool's initializer has already built in every worker."""

    def __init__(self, token: str):
        self.token = token


def _state(setup: "Setup | _Built | None") -> Any:
    if setup is None:
        return None
    if isinstance(setup, _Built):
        return _STATE[setup.token]
    if setup.token not in _STATE:
        if len(_STATE) >= 4:                # a long-lived worker (Dask) serves several runs: keep a few
            _STATE.pop(next(iter(_STATE)))
        _STATE[setup.token] = setup.build()
    return _STATE[setup.token]


def _call(payload: tuple) -> tuple:
    """Worker side of :func:`run_tasks`: ``(index, fn(state, item))``."""
    fn, setup, index, item = payload
    return index, fn(_state(setup), item)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_tasks`. ``results``: ``{index: result}`` of the tasks finished before it
    (worker processes ignore SIGINT and are stopped; queued and running tasks are dropped)."""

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
        Module-level (picklable) ``fn(state, item) -> result``; ``state`` is None without ``setup``.
    items : iterable
        The tasks' inputs (picklable); their order is the order of the returned list.
    setup : Setup, optional
        Per-worker state, built once in each worker process (in this process when in-process).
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
        On Ctrl-C (also one raised by ``progress``), with the results finished so far.
    """
    items = list(items)
    total = len(items)
    own = executor is None
    if own:
        if workers is not None and scheduler is None and int(workers) > 1:
            workers = min(int(workers), max(1, total))
        executor = make_executor(workers=workers, scheduler=scheduler, setup=setup)
    # a pool made here has built the state in each worker: the tasks carry only its token
    sent = _Built(setup.token) if own and setup is not None and isinstance(executor, PoolExecutor) else setup
    done: dict[int, Any] = {}
    try:
        payloads = ((fn, sent, i, item) for i, item in enumerate(items))
        for index, result in executor.map_unordered(_call, payloads):
            done[index] = result
            if progress is not None:
                progress(len(done), total, result)
    except KeyboardInterrupt:
        if own and isinstance(executor, PoolExecutor):
            executor.terminate()
        raise Interrupted(dict(sorted(done.items())), total) from None
    finally:
        if own:
            executor.close()
        if setup is not None:
            _STATE.pop(setup.token, None)     # the in-process state of this run
    return [done[i] for i in range(total)]
