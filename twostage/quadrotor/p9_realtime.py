"""The (P9) call of a control loop: the generated solver's arithmetic without the per-call overhead.

:meth:`P9Problem.solve() <twostage.quadrotor.p9.P9Problem.solve>` is the general API: it validates
the state, takes a lock, evaluates the generated CasADi function through ``Function.buffer()``,
copies four outputs and builds a :class:`~twostage.quadrotor.p9.P9Solution`.  Inside the flight loop
(one call right after a simulated flight, i.e. with cold caches) most of its time is neither the QP
nor the controls: it is the Python it runs and the code and data it touches.  Measured on one call
of the Section 6.4.7 experiment (cold, per part): the state validation alone costs about as much as
the generated C, the ``ctypes`` or ``Function.buffer()`` dispatch about a third of it, and inside the
C, DAQP's set-up (a dozen ``malloc``/``free``, the Cholesky factor of ``H``, ``M = A R^-1`` and
the normalisations) is redone on every call although only the linear term changes.

:class:`RealtimeP9` removes that overhead and keeps the results bit for bit:

* **Set up once.**  A small C driver (:data:`DRIVER_SOURCE`, one library per machine, cached like
  the generated code) calls DAQP's own ``setup_daqp`` once on the same dense data the generated code
  hands it (``H``, ``A`` with explicit zeros, bounds ``(-inf, inf)`` and ``(-inf, b)``, the same
  settings), keeps the workspace, and per call only redoes what depends on ``s_Ns``: ``e = Phi s``,
  ``g = -H e`` (the generated code's loops), ``v = R^-T g`` with the *un-normalised* factor that
  ``setup_daqp`` uses for it (``update_v``), ``d = b + M v`` (``update_d``), the constraint states and
  working set reset to what ``setup_daqp`` leaves, ``daqp_solve``, then ``cost`` and the (6.38)
  controls ``u = K (e - s_N)`` with the generated code's loops.  Same operations in the same order on
  the same numbers: the outputs are identical to the generated function's, which a self-check
  verifies on every build (73 states, every output compared with ``==``; on a mismatch - e.g. a casadi
  wheel with another DAQP - a :class:`~twostage.codegen.CodegenWarning` is issued and the generated
  function is used).
* **Called lean.**  When the interpreter's headers are installed the driver is also a CPython
  extension: :attr:`RealtimeP9.call` is a builtin ``call(s_Ns) -> int`` that copies the state (a
  C-contiguous float64 array of length ``n``, checked) into the driver and solves; no ``ctypes``,
  no numpy call, no allocation.  Without the headers the driver is called through ``ctypes``.
* **Outputs in place.**  ``s_N``, ``cost``, ``lam`` and ``u`` are preallocated arrays overwritten by
  each call (valid when it returned 0); :meth:`RealtimeP9.solution` copies them into a
  :class:`~twostage.quadrotor.p9.P9Solution` afterwards (DAQP's exit flag says ``infeasible``).

Paths (:attr:`RealtimeP9.path`): ``"extension"``, ``"ctypes"`` (the driver), ``"buffer"`` (the
generated function through its own ``Function.buffer()``: plugins other than ``daqp``, options the
driver does not know, or a failed self-check) and ``"python"`` (no compiled backend, e.g. no C
compiler: :meth:`P9Problem.solve` with the problem's backend, outputs copied in place).  One
:class:`RealtimeP9` serves one thread.  Timings: ``python -m twostage.quadrotor.p9_timing --cold`` and
``twostage bench p9``.
"""
from __future__ import annotations

import ctypes
import threading
import warnings

import numpy as np

from twostage import values as v
from twostage import codegen
from twostage.errors import ConfigError, SolverError
from twostage.quadrotor.p9_solution import DAQP_INFEASIBLE, P9Solution

__all__ = ["DRIVER_SOURCE", "DAQP_SETTINGS", "PATHS", "RealtimeP9", "build_driver"]

PATHS = ("extension", "ctypes", "buffer", "python")

#: DAQPSettings fields in the driver's order (``p9rt_new``'s ``settings``/``mask``)
DAQP_SETTINGS = ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "cycle_tol", "iter_limit",
                 "fval_bound", "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt")

#: the driver (DAQP 0.5 API of the casadi wheel); a CPython extension too when P9RT_PYTHON is defined
DRIVER_SOURCE = r"""
/* Real-time (P9) driver: DAQP set up once; per call the generated function's arithmetic. */
#ifdef P9RT_PYTHON
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#endif
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include <daqp/api.h>
#include <daqp/daqp.h>
#include <daqp/utils.h>
#include <daqp/auxiliary.h>
#include <daqp/constants.h>

typedef struct {
  int n, nf, nu, m;
  const double *H, *Phi, *K;
  double *s, *x, *cost, *lam, *u;
  DAQPProblem qp;
  DAQPWorkspace work;
  DAQPSettings settings;
  DAQPResult res;
  double *Hd, *Ad, *blower, *bupper, *lamfull, *Rinv0, *e, *g, *t;
  int *sense, *sense0;
  int exitflag, iterations;
} p9rt;

/* z += x y with x column-major (nrow_x, ncol_x): casadi_mtimes_dense (tr = 0, ncol_y = 1) */
static void mtimes_dense(const double* x, int nrow_x, int ncol_x, const double* y, double* z) {
  int j, k;
  for (j = 0; j < nrow_x; ++j)
    for (k = 0; k < ncol_x; ++k)
      z[j] += x[j + k*nrow_x] * y[k];
}

void p9rt_free(p9rt* h) {
  if (!h) return;
  if (h->work.lam) { h->work.settings = NULL; free_daqp_workspace(&h->work); free_daqp_ldp(&h->work); }
  free(h->Hd); free(h->Ad); free(h->blower); free(h->bupper); free(h->lamfull); free(h->Rinv0);
  free(h->e); free(h->g); free(h->t); free(h->sense); free(h->sense0);
  free(h);
}

/* H, Phi: (n, n) column-major; A: (nf, n) row-major, dense; K: (nu, n) column-major; s, x, cost, lam, u:
   the caller's input/output arrays.  set/mask: DAQPSettings in the order of DAQP_SETTINGS, bit i of mask
   set = use set[i].  *status: 0, DAQP's setup flag (< 0), or -101 (eps_prox != 0), -102 (diagonal H or
   binary constraints), -103 (active constraints after the set-up), -104 (factor), -100 (memory). */
p9rt* p9rt_new(int n, int nf, int nu, const double* H, const double* Phi, const double* A,
               const double* b, const double* K, double* s, double* x, double* cost, double* lam,
               double* u, const double* set, int mask, int* status) {
  int i, m = n + nf;
  double* Rn;
  p9rt* h = (p9rt*) calloc(1, sizeof(p9rt));
  *status = -100;
  if (!h) return NULL;
  h->n = n; h->nf = nf; h->nu = nu; h->m = m;
  h->H = H; h->Phi = Phi; h->K = K; h->s = s; h->x = x; h->cost = cost; h->lam = lam; h->u = u;
  h->Hd = (double*) malloc(n*n*sizeof(double));
  h->Ad = (double*) malloc(nf*n*sizeof(double));
  h->blower = (double*) malloc(m*sizeof(double));
  h->bupper = (double*) malloc(m*sizeof(double));
  h->lamfull = (double*) malloc(m*sizeof(double));
  h->Rinv0 = (double*) malloc((n*(n+1)/2)*sizeof(double));
  h->e = (double*) calloc(n, sizeof(double));
  h->g = (double*) calloc(n, sizeof(double));
  h->t = (double*) calloc(n, sizeof(double));
  h->sense = (int*) calloc(m, sizeof(int));
  h->sense0 = (int*) calloc(m, sizeof(int));
  if (!h->Hd || !h->Ad || !h->blower || !h->bupper || !h->lamfull || !h->Rinv0 || !h->e || !h->g || !h->t
      || !h->sense || !h->sense0) { p9rt_free(h); return NULL; }
  memcpy(h->Hd, H, n*n*sizeof(double));
  memcpy(h->Ad, A, nf*n*sizeof(double));
  for (i = 0; i < n; ++i) { h->blower[i] = -INFINITY; h->bupper[i] = INFINITY; }
  for (i = 0; i < nf; ++i) { h->blower[n+i] = -INFINITY; h->bupper[n+i] = b[i]; }
  daqp_default_settings(&h->settings);
  if (mask & 1) h->settings.primal_tol = set[0];
  if (mask & 2) h->settings.dual_tol = set[1];
  if (mask & 4) h->settings.zero_tol = set[2];
  if (mask & 8) h->settings.pivot_tol = set[3];
  if (mask & 16) h->settings.progress_tol = set[4];
  if (mask & 32) h->settings.cycle_tol = (int) set[5];
  if (mask & 64) h->settings.iter_limit = (int) set[6];
  if (mask & 128) h->settings.fval_bound = set[7];
  if (mask & 256) h->settings.eps_prox = set[8];
  if (mask & 512) h->settings.eta_prox = set[9];
  if (mask & 1024) h->settings.rho_soft = set[10];
  if (mask & 2048) h->settings.rel_subopt = set[11];
  if (mask & 4096) h->settings.abs_subopt = set[12];
  if (h->settings.eps_prox != 0) { *status = -101; p9rt_free(h); return NULL; }
  h->qp.n = n; h->qp.m = m; h->qp.ms = n;
  h->qp.H = h->Hd; h->qp.f = h->g; h->qp.A = h->Ad;
  h->qp.bupper = h->bupper; h->qp.blower = h->blower; h->qp.sense = h->sense;
  h->work.settings = &h->settings;
  i = setup_daqp(&h->qp, &h->work, &h->res.setup_time);
  if (i < 0) { *status = i; p9rt_free(h); return NULL; }
  if (h->work.Rinv == NULL || h->work.bnb != NULL) { *status = -102; p9rt_free(h); return NULL; }
  for (i = 0; i < m; ++i) {
    h->sense0[i] = h->work.sense[i];
    if (h->sense0[i] & ACTIVE) { *status = -103; p9rt_free(h); return NULL; }
  }
  /* the inverse Cholesky factor before normalize_Rinv: what setup_daqp computes v with */
  Rn = h->work.Rinv; h->work.Rinv = h->Rinv0;
  i = update_Rinv(&h->work);
  h->work.Rinv = Rn;
  if (i < 0) { *status = -104; p9rt_free(h); return NULL; }
  *status = 0;
  return h;
}

/* One (P9) solve at the state in h->s; 0 = optimal (outputs written), 1 = not (see p9rt_exitflag). */
int p9rt_solve(p9rt* h) {
  int i, n = h->n, nf = h->nf;
  double* Rn;
  double c;
  DAQPWorkspace* work = &h->work;
  for (i = 0; i < n; ++i) { h->e[i] = 0; h->g[i] = 0; }
  mtimes_dense(h->Phi, n, n, h->s, h->e);          /* e = Phi s */
  mtimes_dense(h->H, n, n, h->e, h->g);            /* H e */
  for (i = 0; i < n; ++i) h->g[i] = -h->g[i];      /* g = -H e */
  /* the workspace as setup_daqp leaves it for this linear term */
  memcpy(work->sense, h->sense0, h->m*sizeof(int));
  reset_daqp_workspace(work);
  Rn = work->Rinv; work->Rinv = h->Rinv0;
  update_v(h->g, work, UPDATE_Rinv);
  work->Rinv = Rn;
  update_d(work);
  activate_constraints(work);
  h->res.x = h->x; h->res.lam = h->lamfull;
  daqp_solve(&h->res, work);
  h->exitflag = h->res.exitflag; h->iterations = h->res.iter;
  if (h->res.exitflag != EXIT_OPTIMAL) return 1;
  for (i = 0; i < n; ++i) h->e[i] -= h->x[i];      /* z = e - s_N */
  for (i = 0; i < n; ++i) h->t[i] = 0;
  mtimes_dense(h->H, n, n, h->e, h->t);
  c = 0;
  for (i = 0; i < n; ++i) c += h->e[i] * h->t[i];
  *h->cost = 0.5 * c;
  for (i = 0; i < nf; ++i) h->lam[i] = h->lamfull[n+i];
  for (i = 0; i < h->nu; ++i) h->u[i] = 0;
  mtimes_dense(h->K, h->nu, n, h->e, h->u);        /* u = K z */
  return 0;
}

int p9rt_exitflag(p9rt* h) { return h->exitflag; }
int p9rt_iterations(p9rt* h) { return h->iterations; }

#ifdef P9RT_PYTHON
/* call(s_Ns) -> int: self is a capsule that owns the handle and a reference to the bound arrays */
static PyObject* p9rt_py_call(PyObject* self, PyObject* arg) {
  p9rt* h = (p9rt*) PyCapsule_GetPointer(self, "p9rt");
  if (!h) return NULL;
  if (!PyArray_Check(arg) || PyArray_TYPE((PyArrayObject*) arg) != NPY_DOUBLE
      || !PyArray_IS_C_CONTIGUOUS((PyArrayObject*) arg) || PyArray_SIZE((PyArrayObject*) arg) != h->n) {
    PyErr_Format(PyExc_TypeError, "s_Ns: expected a C-contiguous float64 array of %d entries", h->n);
    return NULL;
  }
  memcpy(h->s, PyArray_DATA((PyArrayObject*) arg), h->n * sizeof(double));
  return PyLong_FromLong(p9rt_solve(h));
}
static PyMethodDef p9rt_call_def = {"call", p9rt_py_call, METH_O, "call(s_Ns) -> 0 if optimal"};
static void p9rt_capsule_free(PyObject* cap) {
  PyObject* keep = (PyObject*) PyCapsule_GetContext(cap);
  p9rt_free((p9rt*) PyCapsule_GetPointer(cap, "p9rt"));
  Py_XDECREF(keep);
}
/* bind(handle, keepalive) -> call; the capsule takes over the handle (freed with the last reference) */
static PyObject* p9rt_py_bind(PyObject* self, PyObject* args) {
  PyObject *hobj, *keep, *cap, *fn;
  void* h;
  if (!PyArg_ParseTuple(args, "OO", &hobj, &keep)) return NULL;
  h = PyLong_AsVoidPtr(hobj);
  if (!h) { if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "null handle"); return NULL; }
  cap = PyCapsule_New(h, "p9rt", p9rt_capsule_free);
  if (!cap) return NULL;
  Py_INCREF(keep);
  if (PyCapsule_SetContext(cap, keep)) { Py_DECREF(keep); PyCapsule_SetDestructor(cap, NULL); Py_DECREF(cap); return NULL; }
  fn = PyCFunction_New(&p9rt_call_def, cap);
  Py_DECREF(cap);
  return fn;
}
static PyMethodDef p9rt_methods[] = {{"bind", p9rt_py_bind, METH_VARARGS, "bind(handle, keepalive) -> call"},
                                     {NULL, NULL, 0, NULL}};
static struct PyModuleDef p9rt_module = {PyModuleDef_HEAD_INIT, "p9rt_daqp", NULL, -1, p9rt_methods};
PyMODINIT_FUNC PyInit_p9rt_daqp(void) { import_array(); return PyModule_Create(&p9rt_module); }
#endif
"""

_NAME = "p9rt_daqp"
_drivers: dict[str, tuple] = {}          # cache directory -> (path, extension module or None, BuildInfo)
_drivers_lock = threading.Lock()


def build_driver(cache_dir=None):
    """Compile (or take from the cache) and load the real-time driver.

    Parameters
    ----------
    cache_dir : path, optional
        See :func:`twostage.codegen.resolve_cache_dir`.

    Returns
    -------
    (ctypes.CDLL, module or None, BuildInfo) or None
        The library, its extension module (``None`` when the CPython headers are missing or the
        extension does not build) and its build; ``None`` when no driver can be built (no compiler,
        compiler errors: no warning here, the caller decides).
    """
    key = str(codegen.resolve_cache_dir(cache_dir))
    with _drivers_lock:
        if key in _drivers:
            return _drivers[key]
        out = None
        incs = codegen.extension_include_dirs()
        attempts = ([(f"/* {codegen.extension_tag()} */\n" + DRIVER_SOURCE, {"P9RT_PYTHON": 1}, incs)]
                    if incs is not None else [])
        attempts.append((DRIVER_SOURCE, {}, []))
        for source, defines, include in attempts:
            info = codegen.build_shared_library(source, _NAME, libraries=codegen.CONIC_LIBRARIES["daqp"],
                                                defines=defines, include_dirs=include, cache_dir=cache_dir,
                                                warn=False)
            if info is None:
                continue
            try:
                lib = ctypes.CDLL(str(info.path))
                module = codegen.load_extension(_NAME, info.path) if defines else None
            except (OSError, ImportError):
                continue
            _declare(lib)
            out = (lib, module, info)
            break
        _drivers[key] = out
        return out


def _declare(lib) -> None:
    P, I = ctypes.c_void_p, ctypes.c_int
    lib.p9rt_new.restype = P
    lib.p9rt_new.argtypes = [I, I, I] + [P] * 11 + [I, ctypes.POINTER(I)]
    lib.p9rt_solve.restype, lib.p9rt_solve.argtypes = I, [P]
    lib.p9rt_exitflag.restype, lib.p9rt_exitflag.argtypes = I, [P]
    lib.p9rt_iterations.restype, lib.p9rt_iterations.argtypes = I, [P]
    lib.p9rt_free.restype, lib.p9rt_free.argtypes = None, [P]


def _self_check_states(n: int) -> np.ndarray:
    """73 deterministic states from 0.01 to 100 in scale (most with active target facets), and zero."""
    rng = np.random.default_rng(20240613)
    S = [rng.normal(size=(8, n)) * sc for sc in np.logspace(-2, 2, 9)]
    return np.vstack([np.zeros((1, n))] + S)


class RealtimeP9:
    """Allocation-free (P9) solves for a control loop (see the module docstring).

    Parameters
    ----------
    p9 : P9Problem
        The problem (its data are bound at construction).
    path : str, optional
        Force a path of :data:`PATHS` (default: the fastest available).  ``"extension"`` and
        ``"ctypes"`` need the compiled backend and the ``daqp`` plugin; ``"buffer"`` the compiled
        backend; ``"python"`` always works.
    cache_dir : path, optional
        Where the driver library is cached (default: the problem's ``cache_dir``).

    Attributes
    ----------
    path : str
        The path in use.
    backend : str
        ``backend`` of the solutions (``"compiled"`` for the first three paths).
    call : callable
        ``call(s_Ns) -> int``: 0 when optimal (the outputs are written).  On the ``"extension"`` path
        ``s_Ns`` must be a C-contiguous float64 array of length ``n`` (``TypeError`` otherwise); the
        other paths accept what :meth:`P9Problem.solve` accepts.  No validation beyond that: use
        :meth:`__call__` for arbitrary input.
    s_N, cost, lam, u : ndarray
        ``(n,)``, ``(1,)``, ``(n_f,)``, ``(N - Ns, m)``, overwritten by every optimal call.
    """

    def __init__(self, p9, path: str | None = None, *, cache_dir=None) -> None:
        if path is not None and path not in PATHS:
            raise ConfigError(f"path: must be one of {PATHS}, got {path!r}")
        self.p9 = p9
        self._requested = path
        self.n, self.n_facets, self.n_steps, self.m = p9.n, p9.n_facets, p9.n_steps, p9.m
        self._x = np.zeros(self.n)
        self.cost = np.zeros(1)
        self.lam = np.zeros(self.n_facets)
        self._u = np.zeros(self.m * self.n_steps)
        self.s_N = self._x
        self.u = self._u.reshape(self.n_steps, self.m)
        self._s = np.zeros(self.n)
        self._handle = None
        self._lib = None
        self._last = None                          # python path: last P9Solution; buffer path: last ret
        self.build_info = None
        self.fallback_reason = None
        compiled = p9.backend == "compiled" and p9._ext is not None
        want = path or ("extension" if compiled else "python")
        if want in ("extension", "ctypes", "buffer") and not compiled:
            raise ConfigError(f"path: {want!r} needs the compiled backend (backend is {p9.backend!r})")
        if want in ("extension", "ctypes"):
            reason = self._driver(want, cache_dir if cache_dir is not None else p9._cache_dir)
            if reason is not None:
                if path is not None:
                    raise ConfigError(f"path: {want!r} unavailable ({reason})")
                self.fallback_reason = reason
                want = "buffer"
        if want == "buffer":
            self._buffer_path()
        elif want == "python":
            self._python_path()
        self.backend = "compiled" if self.path != "python" else p9.backend

    # ------------------------------------------------------------------ paths
    def _driver(self, want: str, cache_dir) -> str | None:
        """Set up the driver path; the reason it is unavailable, or ``None``."""
        p9 = self.p9
        if p9.plugin != "daqp":
            return f"plugin {p9.plugin!r} (the driver is for daqp)"
        opts = dict(p9._plugin_opts.get("daqp", {}))
        unknown = sorted(set(opts) - set(DAQP_SETTINGS))
        if unknown:
            return f"daqp options {unknown} unknown to the driver"
        built = build_driver(cache_dir)
        if built is None:
            return "the driver does not compile here"
        lib, module, info = built
        if want == "extension" and module is None:
            if self._forced(want):
                return "no CPython headers (the driver is loaded through ctypes only)"
            want = "ctypes"
        settings = np.zeros(len(DAQP_SETTINGS))
        mask = 0
        for i, name in enumerate(DAQP_SETTINGS):
            if name in opts:
                settings[i] = float(opts[name])
                mask |= 1 << i
        n, nf = self.n, self.n_facets
        self._data = [np.ascontiguousarray(p9.H.ravel(order="F")), np.ascontiguousarray(p9.Phi.ravel(order="F")),
                      np.zeros((nf, n)), p9.b.copy(), np.ascontiguousarray(p9._Kst.ravel(order="F"))]
        self._data[2][:, :2] = p9.A[:, :2]          # A with +0.0 beside the positions, as densified
        status = ctypes.c_int()
        d = [a.ctypes.data for a in self._data]
        h = lib.p9rt_new(n, nf, self.m * self.n_steps, d[0], d[1], d[2], d[3], d[4], self._s.ctypes.data,
                         self._x.ctypes.data, self.cost.ctypes.data, self.lam.ctypes.data, self._u.ctypes.data,
                         settings.ctypes.data, mask, ctypes.byref(status))
        if not h:
            return f"driver set-up failed (status {status.value})"
        self._lib, self.build_info = lib, info
        keep = (self._data, self._s, self._x, self.cost, self.lam, self._u, settings)
        if want == "extension":
            self.call = module.bind(h, keep)         # the capsule owns the handle from here on
            self._handle = h
            self._owns = False
        else:
            solve, hv = lib.p9rt_solve, ctypes.c_void_p(h)
            s_in = self._s

            def call(s, _s=s_in, _solve=solve, _h=hv, _keep=keep):
                _s[:] = s
                return _solve(_h)
            self.call = call
            self._handle = h
            self._owns = True
        self.path = want
        bad = self._self_check()
        if bad is not None:
            self.close()
            if self._forced(want):
                raise SolverError(f"real-time driver disagrees with the generated function ({bad})")
            codegen._warn_once("p9rt-mismatch", f"the real-time (P9) driver disagrees with the generated "
                               f"function ({bad}); using the generated function through Function.buffer()")
            return f"self-check failed ({bad})"
        return None

    def _forced(self, want: str) -> bool:
        return self._requested == want

    def _buffer_path(self) -> None:
        p9 = self.p9
        fb, ev = p9._ext.buffer()
        ins = [self._s] + p9._data_arrays()
        outs = [self._x, self.cost, self.lam, self._u]
        for i, a in enumerate(ins):
            fb.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            fb.set_res(i, memoryview(a))
        state = {"ret": 0}

        def call(s, _s=self._s, _ev=ev, _fb=fb, _keep=ins, _state=state):
            _s[:] = s
            _ev()
            r = _state["ret"] = _fb.ret()
            return r
        self._bufstate = state
        self.call = call
        self.path = "buffer"

    def _python_path(self) -> None:
        p9 = self.p9

        def call(s):
            sol = self._last = p9.solve(s)
            if not sol.optimal:
                return 1
            self._x[:] = sol.s_N
            self.cost[0] = sol.cost
            self.lam[:] = sol.lam
            self.u[:] = sol.u
            return 0
        self.call = call
        self.path = "python"

    def _self_check(self) -> str | None:
        """Compare the driver with the generated function on :func:`_self_check_states` (``==``)."""
        p9 = self.p9
        for k, s in enumerate(_self_check_states(self.n)):
            with p9._lock:
                fb, ev, ins, outs = p9._buffer("compiled")
                ins[0][:] = s
                ev()
                ret = fb.ret()
                ref = [o.copy() for o in outs]
            r = self.call(s)
            if (ret == 0) != (r == 0):
                return f"state {k}: return codes {ret} and {r}"
            if ret == 0 and not all(np.array_equal(a, b) for a, b in
                                    zip(ref, (self._x, self.cost, self.lam, self._u))):
                return f"state {k}: outputs differ"
        return None

    # ------------------------------------------------------------------ API
    def __call__(self, s_Ns) -> int:
        """:attr:`call` on a validated copy of ``s_Ns`` (any array-like of ``n`` finite values)."""
        return self.call(np.ascontiguousarray(v.vector(s_Ns, "s_Ns", self.n), dtype=float))

    @property
    def exitflag(self) -> int | None:
        """DAQP's exit flag of the last call (driver paths; ``None`` otherwise)."""
        if self.path in ("extension", "ctypes") and self._handle is not None:
            return int(self._lib.p9rt_exitflag(self._handle))
        return None

    def solution(self) -> P9Solution:
        """The last call's result as a :class:`~twostage.quadrotor.p9.P9Solution` (copies).

        Returns
        -------
        P9Solution
            ``"optimal"`` with copies of the outputs, or ``"infeasible"``.

        Raises
        ------
        SolverError
            If the last call failed for another reason than infeasibility.
        """
        if self.path == "python":
            if self._last is None:
                raise SolverError("no call yet")
            return self._last
        if self.path == "buffer":
            ret = self._bufstate["ret"]
            if ret == 0:
                return P9Solution("optimal", "compiled", self._x.copy(), float(self.cost[0]), self.lam.copy(),
                                  self.u.copy(), {"ret": 0, "path": "buffer"})
            sol = self.p9._solve_interpreted(self._s.copy())
            info = dict(sol.info, ret=int(ret), path="buffer", classified_by="interpreted")
            if sol.status == "infeasible":
                return P9Solution("infeasible", "compiled", info=info)
            raise SolverError(f"compiled {self.p9.plugin} failed (return code {ret}) but the interpreted "
                              "solver succeeded; inconsistent results")
        flag = self.exitflag
        info = {"ret": 0 if flag == 1 else 1, "path": self.path, "exitflag": flag,
                "iterations": int(self._lib.p9rt_iterations(self._handle))}
        if flag == 1:
            return P9Solution("optimal", "compiled", self._x.copy(), float(self.cost[0]), self.lam.copy(),
                              self.u.copy(), info)
        if flag == DAQP_INFEASIBLE:
            return P9Solution("infeasible", "compiled", info=info)
        raise SolverError(f"daqp failed (exit flag {flag})")

    def close(self) -> None:
        """Release the driver (the ``ctypes`` path; on the extension path the last reference to
        :attr:`call` does)."""
        h, self._handle = self._handle, None
        if h is not None and getattr(self, "_owns", False):
            self._lib.p9rt_free(h)
        if h is not None and not getattr(self, "_owns", False):
            self.call = None                          # drops the capsule (and the handle) with it

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"RealtimeP9(path={self.path!r}, n={self.n}, n_facets={self.n_facets}, n_steps={self.n_steps})"
