"""Compiled (numba) closed loop of the complex actuator model for :func:`actuator_sim.simulate`.

One seed at a time, the loop :func:`actuator_sim.simulate` runs for ``model: complex``: at
each sample the sensors are read, the digital position PI computes the speed command, and
the plant is advanced by ``nsub`` semi-implicit Euler sub-steps of
:meth:`ComplexActuator.step` with the fault and load of each sub-step. Every expression
mirrors the NumPy code (same operations, same order, no fastmath), so the result is the
NumPy simulator's (``test/test_sim_jit.py`` checks it sample by sample). The noises, the
reference and the fault signals are computed by the caller with NumPy, exactly as before.
:func:`run_complex_pw` is the same loop (the shared :func:`_substep`) with f_a and Q_l given as
piecewise-constant signals, for the long continuous-operation runs of :mod:`fdi_ros.sim.shift`.
"""
from __future__ import annotations

import math

import numpy as np

from ..models.actuator_jit import available, njit  # noqa: F401  (available: re-exported)

#: order of the physical parameters in the array :func:`run_complex` takes
COMPLEX_PARAMS = ("Kr", "taui", "imax", "kg", "dg", "N", "Kq", "bm", "Qcm", "Qsm", "Jm",
                  "Qcl", "Qsl", "Jl", "tauf", "beta", "smax", "alpha", "Kp", "nmax")


def param_array(q, model) -> np.ndarray:
    """:class:`ActuatorParams` values in :data:`COMPLEX_PARAMS` order, then the model's
    stick band, end-stop spring and damper."""
    v = [float(getattr(q, k)) for k in COMPLEX_PARAMS]
    v += [float(model.v_stick), float(model.k_stop), float(model.d_stop)]
    return np.array(v, float)


@njit(cache=True, nogil=True)
def _sign(v):
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return v  # 0.0 (and nan) as np.sign


@njit(cache=True, nogil=True)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True, nogil=True)
def _friction(v, drive, Qc, Qs, band):
    if abs(v) < band:
        return _clip(drive, -Qs, Qs)
    return Qc * _sign(v)


@njit(cache=True, nogil=True)
def _substep(c, h, x0, x1, x2, x3, x4, x5, u0, p0, p2):
    """One semi-implicit Euler sub-step of :meth:`ComplexActuator.step` (fault p0 = f_a,
    load p2 = Q_l held over the sub-step); returns the six new states."""
    Kr, taui, imax, kg, dg, N, Kq, bm, Qcm, Qsm, Jm, Qcl, Qsl, Jl, tauf, beta = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13],
        c[14], c[15])
    smax = c[16]
    v_stick, k_stop, d_stop = c[20], c[21], c[22]
    # ComplexActuator._torques
    e = x0 - x2
    i_ref = Kr * (e + x1 / taui) + p0
    i_m = _clip(i_ref, -imax, imax)
    sat = (i_ref > imax and e > 0) or (i_ref < -imax and e < 0)
    d = x4 - x5
    if d > beta:
        bl = d - beta
    elif d < -beta:
        bl = d + beta
    else:
        bl = 0.0
    Qg = kg * bl + (dg * (x2 / N - x3) if bl != 0.0 else 0.0)
    over = abs(x5) - smax
    Qstop = _sign(x5) * (k_stop * over) + d_stop * x3 if over > 0 else 0.0
    # ComplexActuator.f
    drive_m = Kq * i_m - bm * x2 - Qg / N
    drive_l = Qg - p2 - Qstop
    Fm = _friction(x2, drive_m, Qcm, Qsm, v_stick)
    Fl = _friction(N * x3, drive_l, Qcl, Qsl, v_stick)
    dx0 = (u0 - x0) / tauf
    dx1 = 0.0 if sat else e
    dx2 = (drive_m - Fm) / Jm
    dx3 = (drive_l - Fl) / Jl
    # ComplexActuator.step
    n_m_old = x2
    n_l_old = x3
    x0 += h * dx0
    x1 += h * dx1
    n_m = n_m_old + h * dx2
    n_l = n_l_old + h * dx3
    if n_m * n_m_old < 0 and abs(n_m_old) >= v_stick:
        n_m = 0.0
    if n_l * n_l_old < 0 and abs(N * n_l_old) >= v_stick:
        n_l = 0.0
    x2 = n_m
    x3 = n_l
    x4 += h * n_m / N
    x5 += h * n_l
    return x0, x1, x2, x3, x4, x5


@njit(cache=True, nogil=True)
def _sample(alpha, Kp, nmax, T_over_Tip, k, x0, x1, x2, x3, x4, x5, esum, s_ref, f_s, v_n, v_s,
            v_d, n_m_out, s_m_out, n_ref_out, xs):
    """Sample k of the digital loop: the measurements (noise, sensor fault), the position PI
    and its speed command, recorded with the true states; → (the PI's new sum, the speed
    demand applied over the sample, command plus v_d)."""
    s_m = alpha * x4 + f_s[k] + v_s[k]
    n_m_meas = x2 + v_n[k]
    e_p = s_ref[k] - s_m
    esum += e_p
    n_ref = _clip(Kp * (e_p + T_over_Tip * esum), -nmax, nmax)
    n_m_out[k] = n_m_meas
    s_m_out[k] = s_m
    n_ref_out[k] = n_ref
    xs[k, 0] = x0
    xs[k, 1] = x1
    xs[k, 2] = x2
    xs[k, 3] = x3
    xs[k, 4] = x4
    xs[k, 5] = x5
    return esum, n_ref + v_d[k]


@njit(cache=True, nogil=True)
def run_complex(c, T_over_Tip, h, nsub, s_ref, f_s, v_n, v_s, v_d, fa, ql, n_m_out, s_m_out,
                n_ref_out, xs):
    """One seed: K samples (``fa``, ``ql`` of shape (K, nsub) on the sub-step grid);
    fills the measured speed and position, the command and the true states (K, 6)."""
    alpha, Kp, nmax = c[17], c[18], c[19]
    K = s_ref.shape[0]
    x0 = x1 = x2 = x3 = x4 = x5 = 0.0
    esum = 0.0
    for k in range(K):
        esum, u0 = _sample(alpha, Kp, nmax, T_over_Tip, k, x0, x1, x2, x3, x4, x5, esum, s_ref,
                           f_s, v_n, v_s, v_d, n_m_out, s_m_out, n_ref_out, xs)
        for j in range(nsub):
            x0, x1, x2, x3, x4, x5 = _substep(c, h, x0, x1, x2, x3, x4, x5, u0, fa[k, j],
                                              ql[k, j])


@njit(cache=True, nogil=True)
def _pw_index(bt, i, t):
    """Advance the breakpoint index ``i`` of a piecewise-constant signal to time ``t``
    (a breakpoint at t_b applies from t >= t_b - 1e-12, as :class:`Scenario`'s signals)."""
    while i + 1 < bt.shape[0] and t >= bt[i + 1] - 1e-12:
        i += 1
    return i


@njit(cache=True, nogil=True)
def run_complex_pw(c, T_over_Tip, T, h, nsub, s_ref, f_s, v_n, v_s, v_d, fa_t, fa_v, ql_t, ql_v,
                   n_m_out, s_m_out, n_ref_out, fa_out, ql_out, xs):
    """:func:`run_complex` with f_a and Q_l given as piecewise-constant signals (breakpoint
    times ``*_t``, increasing, and the value from each breakpoint on ``*_v``; 0 before the
    first) instead of (K, nsub) arrays: long runs need no sub-step grid in memory. The
    sub-step times are ``k·T + j·h`` as in :func:`actuator_sim.simulate`, so a scenario's
    steps fall on the same sub-steps. Also fills the true f_a and Q_l at each sample."""
    alpha, Kp, nmax = c[17], c[18], c[19]
    K = s_ref.shape[0]
    x0 = x1 = x2 = x3 = x4 = x5 = 0.0
    esum = 0.0
    ia = -1
    il = -1
    for k in range(K):
        esum, u0 = _sample(alpha, Kp, nmax, T_over_Tip, k, x0, x1, x2, x3, x4, x5, esum, s_ref,
                           f_s, v_n, v_s, v_d, n_m_out, s_m_out, n_ref_out, xs)
        for j in range(nsub):
            t = k * T + j * h
            ia = _pw_index(fa_t, ia, t)
            il = _pw_index(ql_t, il, t)
            p0 = fa_v[ia] if ia >= 0 else 0.0
            p2 = ql_v[il] if il >= 0 else 0.0
            if j == 0:
                fa_out[k] = p0
                ql_out[k] = p2
            x0, x1, x2, x3, x4, x5 = _substep(c, h, x0, x1, x2, x3, x4, x5, u0, p0, p2)
