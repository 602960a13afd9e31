"""daqp's C solver called directly: ``daqp_quadprog``, the function ``daqp.solve`` calls, through ctypes on
buffers kept from one call to the next (:class:`Workspace`).

On the controller's QPs (9 variables, ≈ 50 rows) ``daqp_quadprog`` takes ≈ 5–7 µs (its setup, the
Cholesky factor and the LDP's rows, ≈ 3–5 µs; the active-set solve ≈ 1 µs), and ``daqp.solve``, its
Cython wrapper, ≈ 2 µs more in a loop of calls (≈ 7 µs more within a control step): it reads its keyword
settings, allocates its output and sense arrays and builds an info dict at every call. Here the
problem's arrays are copied into a workspace of their size,
whose C structs point into them once, and ``daqp_quadprog`` runs with daqp's default settings and the
options given — the same function on the same numbers, so the same answer (``daqp.solve`` is the plain
form, and the tests hold the pair on random QPs).

The structs mirror daqp 0.11's ``include/types.h`` (``DAQPProblem``, ``DAQPSettings``) and
``include/api.h`` (``DAQPResult``); their layout changes between daqp's minor versions, so the direct
call is used only with daqp 0.11.x (:data:`AVAILABLE`; any other version goes through ``daqp.solve``).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import threading
from ctypes import POINTER, c_double, c_int, c_void_p

import daqp
import numpy as np

SUPPORTED = (0, 11)  #: the daqp (major, minor) whose C structs this module mirrors


class Problem(ctypes.Structure):
    """DAQPProblem: min ½ xᵀ H x + fᵀ x s.t. blower ≤ [I; A] x ≤ bupper (the first ``ms`` rows bounds on x)."""

    _fields_ = [("n", c_int), ("m", c_int), ("ms", c_int), ("H", POINTER(c_double)), ("f", POINTER(c_double)),
                ("A", POINTER(c_double)), ("bupper", POINTER(c_double)), ("blower", POINTER(c_double)),
                ("sense", POINTER(c_int)), ("break_points", POINTER(c_int)), ("nh", c_int), ("problem_type", c_int)]


class Settings(ctypes.Structure):
    """DAQPSettings (filled by daqp's own ``daqp_default_settings``, then the options given)."""

    _fields_ = [("primal_tol", c_double), ("dual_tol", c_double), ("zero_tol", c_double), ("pivot_tol", c_double),
                ("progress_tol", c_double), ("cycle_tol", c_int), ("iter_limit", c_int), ("fval_bound", c_double),
                ("eps_prox", c_double), ("eta_prox", c_double), ("rho_soft", c_double), ("rel_subopt", c_double),
                ("abs_subopt", c_double), ("sing_tol", c_double), ("refactor_tol", c_double),
                ("time_limit", c_double), ("w_soft", c_double), ("eq_reduction", c_int), ("presolve", c_int)]


class Result(ctypes.Structure):
    """DAQPResult: x and λ are written into the buffers its pointers give."""

    _fields_ = [("x", POINTER(c_double)), ("lam", POINTER(c_double)), ("fval", c_double), ("soft_slack", c_double),
                ("exitflag", c_int), ("iter", c_int), ("nodes", c_int), ("solve_time", c_double),
                ("setup_time", c_double)]


def _version() -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in importlib.metadata.version("daqp").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return ()


def _library() -> ctypes.CDLL | None:
    """daqp's compiled module as a C library (it exports daqp's C API), if its version is :data:`SUPPORTED`."""
    if _version() != SUPPORTED:
        return None
    try:
        lib = ctypes.CDLL(daqp.__file__)
        quadprog, defaults = lib.daqp_quadprog, lib.daqp_default_settings
    except (OSError, AttributeError, TypeError):
        return None
    quadprog.argtypes = (c_void_p, c_void_p, c_void_p)  # DAQPResult*, DAQPProblem*, DAQPSettings*: addresses
    quadprog.restype = None
    defaults.argtypes = (POINTER(Settings),)
    defaults.restype = None
    return lib


_LIB = _library()
AVAILABLE = _LIB is not None  #: whether :func:`workspace` can be used (daqp 0.11.x, its C API exported)


def _lib() -> ctypes.CDLL:
    if _LIB is None:
        raise RuntimeError(f"daqp's C function is not called directly with daqp {_version()} (this mirrors daqp 0.11)")
    return _LIB


def _pointer(a: np.ndarray, ctype: type = c_double) -> object:
    return a.ctypes.data_as(POINTER(ctype))


def settings(options: dict) -> Settings:
    """daqp's default settings with ``options`` set (TypeError for a name daqp has not, as ``daqp.solve``)."""
    s = Settings()
    _lib().daqp_default_settings(ctypes.byref(s))
    names = {field[0] for field in Settings._fields_}
    for name, value in options.items():
        if name not in names:
            raise TypeError(f"daqp: unknown setting {name!r}")
        setattr(s, name, value)
    return s


class Workspace:
    """The buffers of one problem size — H (n×n), f (n), A ((m − ms)×n), b (rows bupper, blower; 2×m), x (n),
    λ (m), sense (m, zero: every row an inequality, none active at the start) — and the structs pointing
    into them. Fill H, f, A and b, then :meth:`solve`."""

    def __init__(self, n: int, m: int, ms: int) -> None:
        self.H, self.f, self.A = np.zeros((n, n)), np.zeros(n), np.zeros((m - ms, n))
        self.b, self.x, self.lam = np.zeros((2, m)), np.zeros(n), np.zeros(m)
        self.sense = np.zeros(m, dtype=np.intc)  # read only by daqp_quadprog (its workspace has its own copy)
        self.problem = Problem(n, m, ms, _pointer(self.H), _pointer(self.f), _pointer(self.A) if m > ms else None,
                               _pointer(self.b[0]) if m else None, _pointer(self.b[1]) if m else None,
                               _pointer(self.sense, c_int) if m else None, None, 0, 0)
        self.result = Result(_pointer(self.x), _pointer(self.lam) if m else None)
        # their addresses, passed as they are (ctypes checks no pointer types at each call)
        self._result, self._problem = ctypes.addressof(self.result), ctypes.addressof(self.problem)
        self._settings: dict[tuple, tuple[Settings, int]] = {}  # options' items -> their Settings and its address
        self._quadprog = _lib().daqp_quadprog

    def solve(self, options: dict) -> int:
        """daqp_quadprog on the buffers with ``options``; its exit flag (> 0: x holds an optimum)."""
        key = tuple(options.items())
        s = self._settings.get(key)
        if s is None:
            made = settings(options)
            s = self._settings[key] = (made, ctypes.addressof(made))
        self._quadprog(self._result, self._problem, s[1])
        return self.result.exitflag


_SIZES = 32  #: workspaces kept per thread (the controller's problems come in a few sizes: points in view)
_local = threading.local()  # a thread's workspaces, by size: the buffers are not shared between threads


def workspace(n: int, m: int, ms: int) -> Workspace:
    """This thread's :class:`Workspace` for n variables and m rows, of which ms are bounds on x."""
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    key = (n, m, ms)
    ws = cache.get(key)
    if ws is None:
        if len(cache) >= _SIZES:
            cache.clear()
        ws = cache[key] = Workspace(n, m, ms)
    return ws
