"""Timing of the (P9) backends and of the in-loop call: :func:`time_solves`, ``python -m twostage.quadrotor.p9_timing``.

Timings are not asserted anywhere; they depend on the machine and its load.
"""
from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np

from twostage.errors import ConfigError
from twostage.quadrotor.p9 import P9Problem, thesis_example

__all__ = ["time_solves", "TIMING_KEYS", "COLD_TIMING_KEYS", "COLD_FLUSH_BYTES"]


@contextlib.contextmanager
def _quiet_fd1():
    """Send the C-level stdout to /dev/null (OSQP prints "Polishing not needed" even when not verbose)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _stats_us(ns: list[int]) -> dict:
    a = np.asarray(ns, dtype=float) / 1e3
    return {"median_us": float(np.median(a)), "min_us": float(a.min()), "max_us": float(a.max()),
            "mean_us": float(a.mean()), "p99_us": float(np.percentile(a, 99)), "n": int(a.size)}


#: bytes written between the calls of a ``*_cold`` timing (about what one simulated flight leaves behind)
COLD_FLUSH_BYTES = 4 << 20

#: what :func:`time_solves` times by default
TIMING_KEYS = ("compiled", "compiled_ctypes", "compiled_solve", "realtime", "interpreted_buffer", "interpreted",
               "osqp", "clarabel", "cvxpy")
#: on request: the same after a cache flush (:data:`COLD_FLUSH_BYTES`) before every call
COLD_TIMING_KEYS = ("compiled_cold", "compiled_solve_cold", "realtime_cold")


def time_solves(p9: P9Problem, n: int = 2000, *, backends=None, states=None, seed: int = 0,
                n_slow: int = 100) -> dict[str, dict]:
    """Per-solve wall time in microseconds (``time.perf_counter_ns``) for each backend.

    Timings are not asserted anywhere; they depend on the machine.  In a control loop the call
    finds its code and data evicted by what ran since the last one; the ``*_cold`` keys write
    :data:`COLD_FLUSH_BYTES` before every timed call to show that.

    Parameters
    ----------
    p9 : P9Problem
    n : int
        Solves per fast backend.
    backends : iterable of str, optional
        A subset of the keys below (default: all available).
    states : array_like, optional
        (k, n) initial states, cycled (default: random switching states drawn with ``seed``).
    seed : int
    n_slow : int
        The slow backends (interpreted, cvxpy, osqp, clarabel) and the cold timings use ``min(n, n_slow)`` solves.

    Returns
    -------
    dict
        backend -> ``{median_us, min_us, max_us, mean_us, p99_us, n}``.  Keys: ``"compiled"`` (the
        generated C through ``Function.buffer()``: QP + (6.38) controls, input copied in before the clock
        starts), ``"compiled_ctypes"`` (same library through ctypes), ``"compiled_solve"``
        (:meth:`P9Problem.solve`, Python wrapper included), ``"realtime"`` (the in-loop call
        ``P9Problem.realtime().call(s)``: state in, outputs in place), ``"interpreted_buffer"`` (CasADi VM
        through ``Function.buffer()``), ``"interpreted"`` (normal CasADi call, via :meth:`P9Problem.solve`),
        ``"osqp"``, ``"clarabel"`` (native solve after ``update(q)``, plus the controls) and ``"cvxpy"``
        (:data:`TIMING_KEYS`); on request :data:`COLD_TIMING_KEYS`: ``"compiled_cold"``,
        ``"compiled_solve_cold"``, ``"realtime_cold"`` (``min(n, n_slow)`` calls each).
    """
    if states is None:
        rng = np.random.default_rng(seed)
        states = rng.normal(size=(max(n, 1), p9.n))
    states = np.atleast_2d(np.asarray(states, dtype=float))
    wanted = backends or TIMING_KEYS
    out: dict[str, dict] = {}
    clock = time.perf_counter_ns
    k = len(states)
    flush = None

    def in_place(s_in, call):
        """Time ``call()`` on each state written into its input buffer ``s_in`` (the copy is not timed)."""
        t = []
        for i in range(n):
            s_in[:] = states[i % k]
            t0 = clock()
            call()
            t.append(clock() - t0)
        return _stats_us(t)

    def loop(fn, count, cold=False):
        nonlocal flush
        fn(states[0])                                  # warm-up (builds reference solvers, caches)
        if cold and flush is None:
            flush = np.zeros(COLD_FLUSH_BYTES // 8)
        t = []
        for i in range(count):
            s = states[i % k]
            if cold:
                flush += 1.0
            t0 = clock()
            fn(s)
            t.append(clock() - t0)
        return _stats_us(t)

    for name in wanted:
        if name in ("compiled_cold", "compiled_solve_cold", "realtime_cold"):
            if p9._ext is None:
                continue
            if name == "compiled_cold":
                fb, ev, ins, _ = p9._buffer("compiled")

                def fn(s, _s=ins[0], _ev=ev):
                    _s[:] = s
                    _ev()
            elif name == "realtime_cold":
                fn = p9.realtime().call
            else:
                fn = lambda s: p9.solve(s, "compiled")   # noqa: E731
            out[name] = loop(fn, min(n, n_slow), cold=True)
        elif name == "realtime":
            out[name] = loop(p9.realtime().call, n)
        elif name in ("compiled", "interpreted_buffer"):
            which = "compiled" if name == "compiled" else "interpreted"
            if which == "compiled" and p9._ext is None:
                continue
            fb, ev, ins, _ = p9._buffer(which)
            ev()
            out[name] = in_place(ins[0], ev)
        elif name == "compiled_ctypes":
            if p9.build_info is None:
                continue
            raw = p9.raw_ctypes()
            out[name] = in_place(raw._keep[("in", 0)], raw)
            raw.close()
        elif name == "compiled_solve":
            if p9._ext is None:
                continue
            out[name] = loop(lambda s: p9.solve(s, "compiled"), n)
        elif name in ("interpreted", "osqp", "clarabel", "cvxpy"):
            with _quiet_fd1() if name == "osqp" else contextlib.nullcontext():
                out[name] = loop(lambda s, _b=name: p9.solve(s, _b), min(n, n_slow))
        else:
            raise ConfigError(f"backends: unknown timing key {name!r}")
    return out



def _main(argv=None) -> None:  # pragma: no cover - command-line timing report
    import argparse

    ap = argparse.ArgumentParser(description="Time the (P9) backends on the Section 6.4.7 example.")
    ap.add_argument("--facets", type=int, default=16)
    ap.add_argument("-n", type=int, default=20000, help="solves per fast backend")
    ap.add_argument("--slow", type=int, default=300, help="solves per slow backend")
    ap.add_argument("--plugin", default="daqp")
    ap.add_argument("--cold", action="store_true", help="also time after a cache flush (COLD_FLUSH_BYTES) per call")
    args = ap.parse_args(argv)
    p9 = thesis_example(args.facets, plugin=args.plugin)
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, args.n)
    rad = rng.uniform(1.5, 2.0, args.n)
    pos = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    vel = -0.8 * pos / rad[:, None] + rng.normal(scale=0.3, size=(args.n, 2))
    states = np.hstack([pos, vel])
    keys = TIMING_KEYS + (COLD_TIMING_KEYS if args.cold else ())
    res = time_solves(p9, args.n, backends=keys, states=states, n_slow=args.slow)
    print(f"(P9) thesis example: n_f = {p9.n_facets}, N - Ns = {p9.n_steps}, plugin = {p9.plugin}, "
          f"backend = {p9.backend}, library = {p9.build_info.path if p9.build_info else None}, "
          f"in-loop call: {p9.realtime().path} path")
    print(f"{'backend':20s} {'median':>9s} {'min':>9s} {'p99':>9s} {'max':>9s} {'n':>7s}   [us]")
    for name, r in res.items():
        print(f"{name:20s} {r['median_us']:9.2f} {r['min_us']:9.2f} {r['p99_us']:9.2f} {r['max_us']:9.2f} {r['n']:7d}")


if __name__ == "__main__":  # pragma: no cover
    _main()
