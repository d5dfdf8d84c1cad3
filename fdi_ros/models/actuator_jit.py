"""Compiled (numba) closed forms of the linear and soft actuator models for the fast EKF path.

The functions mirror :class:`~fdi_ros.models.actuator.SoftActuator` ``f`` and ``jacobians``
expression by expression (same operation order, no fastmath), on scalars and preallocated
arrays, so the fast estimator (:mod:`fdi_ros.estimation.fast`) computes what the plain NumPy
path computes up to the last-bit differences of ``tanh`` and of summation order. The
physical parameters travel as one float array in the order of :data:`SOFT_PARAMS`
(:func:`soft_param_array`). The linear model needs no compiled closed form: its constant
``A``, ``Bp``, ``Bu`` are passed as arrays. This module imports numba; callers check
:func:`available` first (``fdi_ros.estimation.fast`` does) and fall back to NumPy without it.
"""
from __future__ import annotations

import math

import numpy as np

try:  # numba is optional (extra "fast"); without it the plain path is used
    from numba import njit
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def njit(*a, **k):  # type: ignore[no-redef]
        if a and callable(a[0]):
            return a[0]
        return lambda f: f


def available() -> bool:
    return HAVE_NUMBA


#: order of the physical parameters in the array the compiled functions take
SOFT_PARAMS = ("Kr", "taui", "imax", "kg", "dg", "N", "Kq", "bm", "Qcm", "vsmooth", "Jm",
               "Qcl", "Jl", "tauf")


def soft_param_array(params) -> np.ndarray:
    """The :class:`ActuatorParams` values in :data:`SOFT_PARAMS` order."""
    return np.array([float(getattr(params, k)) for k in SOFT_PARAMS], float)


@njit(cache=True, nogil=True)
def soft_f(x, off, u0, p0, p2, q, out, ooff):
    """Soft model ``f`` for ``x[off:off+6]`` with ``f_a = p0``, ``Q_l = p2`` → ``out[ooff:ooff+6]``."""
    Kr, taui, imax, kg, dg, N, Kq, bm, Qcm, vs, Jm, Qcl, Jl, tauf = (
        q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11], q[12], q[13])
    n_f = x[off]
    i2 = x[off + 1]
    n_m = x[off + 2]
    n_l = x[off + 3]
    s0 = x[off + 4]
    s_l = x[off + 5]
    e = n_f - n_m
    i_ref = Kr * (e + i2 / taui) + p0
    i_m = imax * math.tanh(i_ref / imax)
    Qg = kg * (s0 - s_l) + dg * (n_m / N - n_l)
    dn_m = (Kq * i_m - bm * n_m - Qcm * math.tanh(n_m / vs) - Qg / N) / Jm
    dn_l = (Qg - p2 - Qcl * math.tanh(N * n_l / vs)) / Jl
    out[ooff] = (u0 - n_f) / tauf
    out[ooff + 1] = e
    out[ooff + 2] = dn_m
    out[ooff + 3] = dn_l
    out[ooff + 4] = n_m / N
    out[ooff + 5] = n_l


@njit(cache=True, nogil=True)
def soft_jacobians(x, p0, q, A, Bp):
    """Soft model ``A = ∂f/∂x`` (6×6) and ``Bp = ∂f/∂p`` (6×3) into preallocated zeros
    (``Bu`` is constant: ``[1/tauf, 0, …]``)."""
    Kr, taui, imax, kg, dg, N, Kq, bm, Qcm, vs, Jm, Qcl, Jl, tauf = (
        q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11], q[12], q[13])
    n_f = x[0]
    i2 = x[1]
    n_m = x[2]
    n_l = x[3]
    e = n_f - n_m
    i_ref = Kr * (e + i2 / taui) + p0
    t = math.tanh(i_ref / imax)
    sech2_i = 1.0 - t * t
    t = math.tanh(n_m / vs)
    sech2_m = 1.0 - t * t
    t = math.tanh(N * n_l / vs)
    sech2_l = 1.0 - t * t
    a = Kq * sech2_i * Kr / Jm
    A[0, 0] = -1.0 / tauf
    A[1, 0] = 1.0
    A[1, 2] = -1.0
    A[2, 0] = a
    A[2, 1] = a / taui
    A[2, 2] = -a - (bm + Qcm * sech2_m / vs + dg / N ** 2) / Jm
    A[2, 3] = dg / (N * Jm)
    A[2, 4] = -kg / (N * Jm)
    A[2, 5] = kg / (N * Jm)
    A[3, 2] = dg / (N * Jl)
    A[3, 3] = (-dg - Qcl * N * sech2_l / vs) / Jl
    A[3, 4] = kg / Jl
    A[3, 5] = -kg / Jl
    A[4, 2] = 1.0 / N
    A[5, 3] = 1.0
    Bp[2, 0] = Kq * sech2_i / Jm
    Bp[3, 2] = -1.0 / Jl
