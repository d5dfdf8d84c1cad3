"""Compiled (numba) closed forms of the soft actuator model: its right-hand side and Jacobians.

The functions mirror :class:`~fdi_ros.models.actuator.SoftActuator` ``f`` and ``jacobians``
expression by expression (same operation order, no fastmath), on scalars and preallocated
arrays, so compiled code built on them computes what the NumPy model computes up to the last-bit differences of ``tanh`` and of summation order (the
right-hand side's anti-windup gate takes its logistics from two ``exp`` instead of three
``tanh``, :func:`aw_gate_g`: the same function, rounded differently; and the right-hand
side multiplies by the reciprocals of the parameters it divides by, :data:`RECIPROCALS`:
rounded differently too, the Jacobian divides as the NumPy model does). The
physical parameters travel as one float array in the order of :data:`SOFT_PARAMS`
(:func:`soft_param_array`). The linear model needs no compiled closed form: its constant
``A``, ``Bp``, ``Bu`` are passed as arrays. This module imports numba when installed; callers
check :func:`available` first and fall back to NumPy without it.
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
               "Qcl", "Jl", "tauf", "antiwindup", "aw_di", "aw_de", "limit_width")


#: parameters whose reciprocals the right-hand side multiplies by (:func:`soft_rhs`,
#: :func:`aw_gate_g`) instead of dividing by them
RECIPROCALS = ("taui", "imax", "vsmooth", "N", "Jm", "Jl", "tauf", "aw_di", "aw_de")
#: slot of the derived constant ``exp(imax/aw_di)`` of :func:`aw_gate_g` (``inf`` when it
#: overflows: the tanh form is used), right after the parameters whatever their number
_AWC = len(SOFT_PARAMS)
#: first slot of the reciprocals ``1/p`` for p in :data:`RECIPROCALS` (in that order)
_RCP = _AWC + 1
#: slot of ``limit_width`` in the packed array (0: the tanh limit)
_LW = SOFT_PARAMS.index("limit_width")
#: length of the packed parameter array: :data:`SOFT_PARAMS`, ``exp(imax/aw_di)``, the
#: reciprocals, the load input ℓ
NQ = _RCP + len(RECIPROCALS) + 1
#: slot of the known load input ℓ, the optional fourth entry of p of ``SoftActuator`` (a
#: current carried by the drive; 0 = none): set by the caller before each evaluation
ELL = NQ - 1


def soft_param_array(params) -> np.ndarray:
    """The :class:`ActuatorParams` values in :data:`SOFT_PARAMS` order, then the derived
    constant ``exp(imax/aw_di)`` (slot ``_AWC``, read by :func:`aw_gate_g`) and the
    reciprocals of :data:`RECIPROCALS` (from slot ``_RCP``, read by :func:`soft_rhs` and
    :func:`aw_gate_g`)."""
    q = [float(getattr(params, k)) for k in SOFT_PARAMS]
    r = float(params.imax) / float(params.aw_di)
    q.append(math.exp(r) if r < 700.0 else math.inf)
    with np.errstate(divide="ignore"):
        q.extend(float(np.divide(1.0, float(getattr(params, k)))) for k in RECIPROCALS)
    q.append(0.0)                         # ELL: no load
    assert len(q) == NQ
    return np.array(q, float)


@njit(cache=True, nogil=True)
def _logistic(v):
    return 0.5 * (1.0 + math.tanh(0.5 * v))


@njit(cache=True, nogil=True)
def aw_gate(q, i_ref, e):
    """``SoftActuator``'s anti-windup gate ``g`` and ``∂g/∂i_ref``, ``∂g/∂e`` on scalars."""
    imax = q[2]
    aw = q[14]
    wi = q[15]
    we = q[16]
    Lp = _logistic((i_ref - imax) / wi)
    Ln = _logistic((-i_ref - imax) / wi)
    Le = _logistic(e / we)
    g = aw * (Lp * Le + Ln * (1.0 - Le))
    g_i = aw * (Lp * (1.0 - Lp) * Le - Ln * (1.0 - Ln) * (1.0 - Le)) / wi
    g_e = aw * (Lp - Ln) * Le * (1.0 - Le) / we
    return g, g_i, g_e


@njit(cache=True, nogil=True)
def aw_gate_g(q, i_ref, e):
    """:func:`aw_gate`'s ``g`` alone (the right-hand side needs no partials), with two
    ``exp`` instead of three ``tanh``: ``L(v) = 0.5·(1 + tanh(v/2)) = 1/(1 + e^{−v})``, and
    both current logistics share one exponential, ``e^{∓(i_ref ∓ imax)/aw_di} =
    c·e^{∓i_ref/aw_di}`` with the constant ``c = e^{imax/aw_di}`` (``q[_AWC]``). The
    exponential taken is that of ``−|i_ref|/aw_di`` (≤ 1: no overflow; it underflows to 0
    where the far logistic is 0). Equal to the tanh form up to rounding (a few ulp; the
    compiled RK4 step moved by ≤ 5e-17 of each state's range on the shipped bags);
    the tanh form when ``c`` overflows (``imax/aw_di ≥ 700``). The divisions by aw_di and
    aw_de are products with their reciprocals (``q[_RCP + 7]``, ``q[_RCP + 8]``)."""
    c = q[_AWC]
    if not c < math.inf:
        return aw_gate(q, i_ref, e)[0]
    aw = q[14]
    rwi = q[_RCP + 7]
    rwe = q[_RCP + 8]
    if i_ref >= 0.0:
        E = math.exp(-i_ref * rwi)
        Lp = 1.0 / (1.0 + c * E)          # L((i_ref − imax)/wi)
        Ln = E / (E + c)                  # L((−i_ref − imax)/wi)
    else:
        E = math.exp(i_ref * rwi)
        Ln = 1.0 / (1.0 + c * E)
        Lp = E / (E + c)
    Le = 1.0 / (1.0 + math.exp(-e * rwe))
    return aw * (Lp * Le + Ln * (1.0 - Le))


@njit(cache=True, nogil=True)
def current_limit(q, i):
    """``actuator.current_limit``'s ``i_m`` on a scalar: ``imax·tanh(i/imax)``
    (``limit_width`` 0) or the clip with rounded corners of half width ``limit_width``."""
    imax = q[2]
    w = q[_LW]
    if w <= 0.0:
        return imax * math.tanh(i / imax)
    a = abs(i)
    s = (a - (imax - w)) / (2.0 * w)
    if s <= 0.0:
        m = a
    elif s >= 1.0:
        m = imax
    else:
        m = (imax - w) + (2.0 * w) * (s - s * s * s + 0.5 * s * s * s * s)
    return m if i >= 0.0 else -m


@njit(cache=True, nogil=True)
def current_limit_slope(q, i):
    """``di_m/di`` of :func:`current_limit`."""
    imax = q[2]
    w = q[_LW]
    if w <= 0.0:
        t = math.tanh(i / imax)
        return 1.0 - t * t
    s = (abs(i) - (imax - w)) / (2.0 * w)
    if s <= 0.0:
        return 1.0
    if s >= 1.0:
        return 0.0
    return 1.0 - 3.0 * s * s + 2.0 * s * s * s


@njit(cache=True, nogil=True)
def soft_rhs(q, u0, p0, p2, n_f, i2, n_m, n_l, s0, s_l):
    """Soft model ``f`` on scalars with ``f_a = p0``, ``Q_l = p2``: the six derivatives.
    Every division by a parameter is a product with its reciprocal (:data:`RECIPROCALS`,
    packed from ``q[_RCP]``): a division takes several times a product's latency and the
    80 right-hand sides of a step are latency-bound; the results move by an ulp or so
    against ``SoftActuator.f`` (which divides), far inside the compiled path's 1e-9."""
    Kr, imax, kg, dg, N, Kq, bm, Qcm, Qcl = q[0], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[11]
    r = _RCP
    rtaui, rimax, rvs, rN, rJm, rJl, rtauf = q[r], q[r + 1], q[r + 2], q[r + 3], q[r + 4], \
        q[r + 5], q[r + 6]
    e = n_f - n_m
    ell = q[ELL]
    i_ref = Kr * (e + i2 * rtaui) + p0 + ell
    if q[_LW] > 0.0:
        i_m = current_limit(q, i_ref) - ell
    else:
        i_m = imax * math.tanh(i_ref * rimax) - ell
    g = aw_gate_g(q, i_ref, e)
    n_mN = n_m * rN
    Qg = kg * (s0 - s_l) + dg * (n_mN - n_l)
    dn_m = (Kq * i_m - bm * n_m - Qcm * math.tanh(n_m * rvs) - Qg * rN) * rJm
    dn_l = (Qg - p2 - Qcl * math.tanh(N * n_l * rvs)) * rJl
    return (u0 - n_f) * rtauf, e * (1.0 - g), dn_m, dn_l, n_mN, n_l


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
    i_ref = Kr * (e + i2 / taui) + p0 + q[ELL]
    sech2_i = current_limit_slope(q, i_ref)
    t = math.tanh(n_m / vs)
    sech2_m = 1.0 - t * t
    t = math.tanh(N * n_l / vs)
    sech2_l = 1.0 - t * t
    a = Kq * sech2_i * Kr / Jm
    A[0, 0] = -1.0 / tauf
    g, g_i, g_e = aw_gate(q, i_ref, e)
    d_e = (1.0 - g) - e * (g_e + g_i * Kr)
    A[1, 0] = d_e
    A[1, 1] = -e * g_i * Kr / taui
    A[1, 2] = -d_e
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
    Bp[1, 0] = -e * g_i
    Bp[2, 0] = Kq * sech2_i / Jm
    Bp[3, 2] = -1.0 / Jl
