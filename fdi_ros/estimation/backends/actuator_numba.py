"""The compiled (numba) backend of :class:`~fdi_ros.estimation.ekf.ParameterEKF` for the actuator models.

For the linear and the soft actuator (``backend: numba``, or ``auto`` when numba is
installed) this computes the equations of the NumPy backend
(:mod:`.numpy_backend`) in numba kernels on preallocated buffers:

* prediction (:func:`_predict_ws`, seed eq. 2–6): RK4/Euler sub-steps
  (:data:`.numba_kernels.n_substeps`) of ``[f(x,u,θ); Fθθ]`` with the soft model's closed
  forms (:mod:`fdi_ros.models.actuator_jit`); for the soft model ``F`` from the analytic
  Jacobians and Φ, the ZOH input map Γ and (Van Loan) Qd from the matrix exponential
  :func:`.numba_kernels.expm_ws` of ``[[F, B_u], [0, 0]]·Δt`` (and of the Van Loan block);
  for the linear model F is constant, so Φ and Qd are computed once per Δt by the NumPy
  backend's :meth:`~.numpy_backend.NumpyBackend.discretization` and cached;
  ``P⁻ = ΦPΦᵀ + Qd``;
* update (eq. 7–11): :func:`.numba_kernels.joseph_update`, with the θ-bound projection.

It offers the protocol's fused per-step call (:func:`step_packed`) and the whole-stream
loop (:func:`run_stream`, with the load compensation ℓ rule of ``ParameterEKF`` compiled
in). The results equal the NumPy backend's to rounding (``test/test_fast_equivalence.py``:
1e-9 over every configuration option and the shipped bags).
"""
from __future__ import annotations

import math

import numpy as np

from ...models import actuator_jit as aj
from ..jit_cache import guard as _jit_guard
from .base import FilterSpec, out_layout
from .numba_kernels import (_mm, _mm_bt, _take, available, expm_ws, joseph_update, joseph_ws_size,
                            njit, n_substeps)
from .numpy_backend import NumpyBackend

#: the soft model's right-hand side on scalars (one definition, in ``actuator_jit``)
_soft_rhs = aj.soft_rhs
#: length of the packed soft-model parameter block (``actuator_jit.SOFT_PARAMS`` + derived),
#: a constant of the compiled kernels (cached with them: see ``_jit_guard`` at the end)
_NQ = aj.NQ
#: header of the packed constants: model kind (1 soft, 0 linear), RK4 (1/0), Van Loan (1/0),
#: nx, s2 = σ_d², substeps, T, the load compensation rate α, bounded (1/0), the offset of
#: the update's workspace in W, nu, ny
_HDR = 12


@njit(cache=True, nogil=True)
def _aug_linear(z, u, A, Bp, Bu, Ft, thidx, nx, out, p):
    """``out = [A x + B_u u + B_p p; Fθ θ]`` (p: work vector of the model's parameters)."""
    n = z.shape[0]
    npar = Bp.shape[1]
    for j in range(npar):
        p[j] = 0.0
    for j in range(n - nx):
        p[thidx[j]] = z[nx + j]
    for i in range(nx):
        sx = 0.0
        for j in range(nx):
            sx += z[j] * A[i, j]
        su = 0.0
        for j in range(u.shape[0]):
            su += u[j] * Bu[i, j]
        sp = 0.0
        for j in range(npar):
            sp += p[j] * Bp[i, j]
        out[i] = sx + su + sp
    for j in range(n - nx):
        out[nx + j] = Ft[j] * z[nx + j]




@njit(cache=True, nogil=True)
def _integrate_linear(z, u, dt, nsteps, rk4, A, Bp, Bu, Ft, thidx, nx, k1, k2, k3, k4, tmp, p):
    """RK4 or Euler sub-steps of the linear model's ``[A x + B_u u + B_p p; Fθ θ]`` in place
    on z (work vectors k1…k4, tmp, p)."""
    n = z.shape[0]
    h = dt / nsteps
    x = z
    for _ in range(nsteps):
        _aug_linear(x, u, A, Bp, Bu, Ft, thidx, nx, k1, p)
        if not rk4:
            for i in range(n):
                x[i] = x[i] + h * k1[i]
            continue
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k2, p)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k3, p)
        for i in range(n):
            tmp[i] = x[i] + h * k3[i]
        _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k4, p)
        c = h / 6.0
        for i in range(n):
            x[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])



@njit(cache=True, nogil=True)
def _integrate_soft(z, u0, dt, nsteps, rk4, q, Ft, thidx, nx):
    """RK4 or Euler sub-steps of the soft model's ``[f(x, u, θ); Fθ θ]`` in place on z,
    every stage in scalars: ``x + (0.5·h)·k``, ``x + (h/6)·(k1 + 2k2 + 2k3 + k4)`` (the
    integrator of the NumPy backend, :class:`~fdi_ros.models.base.Integrator`)."""
    n = z.shape[0]
    nt = n - nx
    h = dt / nsteps
    hh = 0.5 * h
    c = h / 6.0
    # θ slots: up to the model's 3 parameters; j0/j2 = slots of f_a (p0) and Q_l (p2)
    j0 = -1
    j2 = -1
    for j in range(nt):
        if thidx[j] == 0:
            j0 = j
        elif thidx[j] == 2:
            j2 = j
    f0 = Ft[0] if nt > 0 else 0.0
    f1 = Ft[1] if nt > 1 else 0.0
    f2 = Ft[2] if nt > 2 else 0.0
    x0, x1, x2, x3, x4, x5 = z[0], z[1], z[2], z[3], z[4], z[5]
    t0 = z[nx] if nt > 0 else 0.0
    t1 = z[nx + 1] if nt > 1 else 0.0
    t2 = z[nx + 2] if nt > 2 else 0.0
    for _ in range(nsteps):
        p0 = t0 if j0 == 0 else (t1 if j0 == 1 else (t2 if j0 == 2 else 0.0))
        p2 = t0 if j2 == 0 else (t1 if j2 == 1 else (t2 if j2 == 2 else 0.0))
        a0, a1, a2, a3, a4, a5 = _soft_rhs(q, u0, p0, p2, x0, x1, x2, x3, x4, x5)
        b0 = f0 * t0
        b1 = f1 * t1
        b2 = f2 * t2
        if not rk4:
            x0 = x0 + h * a0
            x1 = x1 + h * a1
            x2 = x2 + h * a2
            x3 = x3 + h * a3
            x4 = x4 + h * a4
            x5 = x5 + h * a5
            t0 = t0 + h * b0
            t1 = t1 + h * b1
            t2 = t2 + h * b2
            continue
        # stage 2
        y0 = x0 + hh * a0
        y1 = x1 + hh * a1
        y2 = x2 + hh * a2
        y3 = x3 + hh * a3
        y4 = x4 + hh * a4
        y5 = x5 + hh * a5
        u_0 = t0 + hh * b0
        u_1 = t1 + hh * b1
        u_2 = t2 + hh * b2
        p0 = u_0 if j0 == 0 else (u_1 if j0 == 1 else (u_2 if j0 == 2 else 0.0))
        p2 = u_0 if j2 == 0 else (u_1 if j2 == 1 else (u_2 if j2 == 2 else 0.0))
        c0, c1, c2, c3, c4, c5 = _soft_rhs(q, u0, p0, p2, y0, y1, y2, y3, y4, y5)
        d0 = f0 * u_0
        d1 = f1 * u_1
        d2 = f2 * u_2
        # stage 3
        y0 = x0 + hh * c0
        y1 = x1 + hh * c1
        y2 = x2 + hh * c2
        y3 = x3 + hh * c3
        y4 = x4 + hh * c4
        y5 = x5 + hh * c5
        u_0 = t0 + hh * d0
        u_1 = t1 + hh * d1
        u_2 = t2 + hh * d2
        p0 = u_0 if j0 == 0 else (u_1 if j0 == 1 else (u_2 if j0 == 2 else 0.0))
        p2 = u_0 if j2 == 0 else (u_1 if j2 == 1 else (u_2 if j2 == 2 else 0.0))
        e0, e1, e2, e3, e4, e5 = _soft_rhs(q, u0, p0, p2, y0, y1, y2, y3, y4, y5)
        g0 = f0 * u_0
        g1 = f1 * u_1
        g2 = f2 * u_2
        # stage 4
        y0 = x0 + h * e0
        y1 = x1 + h * e1
        y2 = x2 + h * e2
        y3 = x3 + h * e3
        y4 = x4 + h * e4
        y5 = x5 + h * e5
        u_0 = t0 + h * g0
        u_1 = t1 + h * g1
        u_2 = t2 + h * g2
        p0 = u_0 if j0 == 0 else (u_1 if j0 == 1 else (u_2 if j0 == 2 else 0.0))
        p2 = u_0 if j2 == 0 else (u_1 if j2 == 1 else (u_2 if j2 == 2 else 0.0))
        r0, r1, r2, r3, r4, r5 = _soft_rhs(q, u0, p0, p2, y0, y1, y2, y3, y4, y5)
        w0 = f0 * u_0
        w1 = f1 * u_1
        w2 = f2 * u_2
        x0 = x0 + c * (a0 + 2.0 * c0 + 2.0 * e0 + r0)
        x1 = x1 + c * (a1 + 2.0 * c1 + 2.0 * e1 + r1)
        x2 = x2 + c * (a2 + 2.0 * c2 + 2.0 * e2 + r2)
        x3 = x3 + c * (a3 + 2.0 * c3 + 2.0 * e3 + r3)
        x4 = x4 + c * (a4 + 2.0 * c4 + 2.0 * e4 + r4)
        x5 = x5 + c * (a5 + 2.0 * c5 + 2.0 * e5 + r5)
        t0 = t0 + c * (b0 + 2.0 * d0 + 2.0 * g0 + w0)
        t1 = t1 + c * (b1 + 2.0 * d1 + 2.0 * g1 + w1)
        t2 = t2 + c * (b2 + 2.0 * d2 + 2.0 * g2 + w2)
    z[0], z[1], z[2], z[3], z[4], z[5] = x0, x1, x2, x3, x4, x5
    if nt > 0:
        z[nx] = t0
    if nt > 1:
        z[nx + 1] = t1
    if nt > 2:
        z[nx + 2] = t2




@njit(cache=True, nogil=True)
def _soft_disc_ws(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan, Phi, Qd, W):
    """(Φ, Qd) of the soft model linearised at z into Phi, Qd: ``G = [[F, B_u], [0, 0]]·Δt``
    (B_u only with the held input noise s2 = σ_d² > 0), ``E = e^G``: Φ = E₁₁, Γ = E₁₂;
    Qd = Qc·Δt, or with Van Loan (Φ from ``e^M``, ``M = [[−F, Qc], [0, Fᵀ]]·Δt``)
    ``Qd = Φ·(e^M)₁₂``; plus ``s2·Γ Γᵀ``."""
    n = z.shape[0]
    nu = Bu.shape[1]
    nt = n - nx
    N = n + nu if s2 > 0.0 else n
    o = 0
    Ax, o = _take(W, o, nx, nx)
    Bpx, o = _take(W, o, nx, 3)
    G, o = _take(W, o, N, N)
    E, o = _take(W, o, N, N)
    for i in range(nx):
        for j in range(nx):
            Ax[i, j] = 0.0
        for j in range(3):
            Bpx[i, j] = 0.0
    p0 = 0.0
    for j in range(nt):
        if thidx[j] == 0:
            p0 = z[nx + j]
    aj.soft_jacobians(z, p0, q, Ax, Bpx)
    for i in range(N):
        for j in range(N):
            G[i, j] = 0.0
    for i in range(nx):
        for j in range(nx):
            G[i, j] = Ax[i, j] * dt
        for j in range(nt):
            G[i, nx + j] = Bpx[i, thidx[j]] * dt
    for j in range(nt):
        G[nx + j, nx + j] = Ft[j] * dt
    if s2 > 0.0:
        for i in range(nx):
            for j in range(nu):
                G[i, n + j] = Bu[i, j] * dt
    if van_loan:
        M, o = _take(W, o, 2 * n, 2 * n)
        E1, o = _take(W, o, 2 * n, 2 * n)
        for i in range(2 * n):
            for j in range(2 * n):
                M[i, j] = 0.0
        for i in range(n):
            for j in range(n):
                M[i, j] = -G[i, j]
                M[i, n + j] = Qc[i, j] * dt
                M[n + i, n + j] = G[j, i]
        expm_ws(M, E1, W[o:], 2 * n)
        for i in range(n):
            for j in range(n):
                Phi[i, j] = E1[n + j, n + i]
        for i in range(n):
            for j in range(n):
                Qd[i, j] = 0.0
            for k in range(n):
                a = Phi[i, k]
                if a != 0.0:
                    for j in range(n):
                        Qd[i, j] += a * E1[k, n + j]
        if s2 > 0.0:
            expm_ws(G, E, W[o:], nx)   # rows ≥ nx: Fθ·Δt on the diagonal, then zeros
            for i in range(n):
                for j in range(n):
                    g = 0.0
                    for k in range(nu):
                        g += E[i, n + k] * E[j, n + k]
                    Qd[i, j] = Qd[i, j] + s2 * g
        return
    expm_ws(G, E, W[o:], nx)           # rows ≥ nx: Fθ·Δt on the diagonal, then zeros
    for i in range(n):
        for j in range(n):
            Phi[i, j] = E[i, j]
    for i in range(n):
        for j in range(n):
            v = Qc[i, j] * dt
            if s2 > 0.0:
                g = 0.0
                for k in range(nu):
                    g += E[i, n + k] * E[j, n + k]
                v = v + s2 * g
            Qd[i, j] = v


def predict_ws_size(n: int, nu: int) -> int:
    """Floats of workspace :func:`_predict_ws` takes (the Van Loan exponential included)."""
    return 80 * (n + nu) ** 2 + 64


@njit(cache=True, nogil=True)
def _predict_ws(kind, z, P, u, dt, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx, Qc, s2, van_loan,
                Phi_c, Qd_c, W):
    """Seed eq. 2–6 in place on z, P: (Φ, Qd) at the prior z (soft: :func:`_soft_disc_ws`;
    linear: the cached Phi_c, Qd_c), ``nsteps`` integration sub-steps of z with u held,
    ``P⁻ = ½(M + Mᵀ)``, ``M = Φ P Φᵀ + Qd``."""
    n = z.shape[0]
    o = 0
    Phi, o = _take(W, o, n, n)
    Qd, o = _take(W, o, n, n)
    T, o = _take(W, o, n, n)
    M, o = _take(W, o, n, n)
    vec, o = _take(W, o, 6, n)
    if kind == 1:
        _soft_disc_ws(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan, Phi, Qd, W[o:])
        _integrate_soft(z, u[0], dt, nsteps, rk4, q, Ft, thidx, nx)
    else:
        for i in range(n):
            for j in range(n):
                Phi[i, j] = Phi_c[i, j]
                Qd[i, j] = Qd_c[i, j]
        _integrate_linear(z, u, dt, nsteps, rk4, A, Bp, Bu, Ft, thidx, nx,
                          vec[0], vec[1], vec[2], vec[3], vec[4], vec[5])
    _mm(Phi, P, T)
    _mm_bt(T, Phi, M)
    for i in range(n):
        for j in range(n):
            M[i, j] = M[i, j] + Qd[i, j]
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (M[i, j] + M[j, i])



@njit(cache=True, nogil=True)
def _unpack(C, n):
    """The packed constants (``ActuatorNumba._pack``): header scalars, then the arrays."""
    kind = int(C[0])
    rk4 = C[1] != 0.0
    van_loan = C[2] != 0.0
    nx = int(C[3])
    s2 = C[4]
    nu = int(C[10])
    ny = int(C[11])
    nt = n - nx
    o = _HDR
    q = C[o:o + _NQ]
    o += _NQ
    A, o = _take(C, o, nx, nx)
    Bp, o = _take(C, o, nx, 3)
    Bu, o = _take(C, o, nx, nu)
    Ft = C[o:o + nt]
    o += nt
    Qc, o = _take(C, o, n, n)
    H, o = _take(C, o, ny, n)
    R, o = _take(C, o, ny, ny)
    tmin = C[o:o + nt]
    o += nt
    tmax = C[o:o + nt]
    o += nt
    Phi_c, o = _take(C, o, n, n)
    Qd_c, o = _take(C, o, n, n)
    return kind, rk4, van_loan, nx, s2, q, A, Bp, Bu, Ft, Qc, H, R, tmin, tmax, Phi_c, Qd_c


@njit(cache=True, nogil=True)
def predict_packed(z, P, u, dt, ell, thidx, C, W):
    """:func:`_predict_ws` with the packed constants C and the load ℓ held, in place."""
    n = z.shape[0]
    kind, rk4, van_loan, nx, s2, q, A, Bp, Bu, Ft, Qc, H, R, tmin, tmax, Phi_c, Qd_c = _unpack(C, n)
    q[aj.ELL] = ell
    ns = n_substeps(C[5], dt, C[6])
    _predict_ws(kind, z, P, u, dt, ns, rk4, q, A, Bp, Bu, Ft, thidx, nx, Qc, s2, van_loan,
                Phi_c, Qd_c, W[:int(C[9])])


@njit(cache=True, nogil=True)
def step_packed(z, P, u, un, y, dt, predict, ell, thidx, C, W, out):
    """The protocol's fused step: predict over dt with the held command u and load ℓ (when
    ``predict``), then :func:`.numba_kernels.joseph_update` with y, in place on z and P;
    ``out = [z⁺ (n), σ (n), r (ny), S (ny²), NIS, flag]`` (:func:`.base.out_layout`).
    Returns the NIS when z⁺, P⁺ and NIS are all finite (flag 1), else NaN: flag 0 (a
    result not finite), or flag −1 when y or the new command ``un`` is not finite, checked
    first (then nothing is touched)."""
    n = z.shape[0]
    ny = y.shape[0]
    k = 2 * n + ny + ny * ny
    for i in range(ny):
        if not math.isfinite(y[i]):
            out[k + 1] = -1.0
            return math.nan
    for i in range(un.shape[0]):
        if not math.isfinite(un[i]):
            out[k + 1] = -1.0
            return math.nan
    kind, rk4, van_loan, nx, s2, q, A, Bp, Bu, Ft, Qc, H, R, tmin, tmax, Phi_c, Qd_c = _unpack(C, n)
    wo = int(C[9])
    if predict:
        q[aj.ELL] = ell
        ns = n_substeps(C[5], dt, C[6])
        _predict_ws(kind, z, P, u, dt, ns, rk4, q, A, Bp, Bu, Ft, thidx, nx, Qc, s2, van_loan,
                    Phi_c, Qd_c, W[:wo])
    ro = out[2 * n:2 * n + ny]
    So = out[2 * n + ny:k].reshape((ny, ny))
    nis, fin = joseph_update(z, P, y, H, R, tmin, tmax, C[8] != 0.0, nx, W[wo:], ro, So)
    for i in range(n):
        out[i] = z[i]
        out[n + i] = math.sqrt(max(P[i, i], 0.0))
    out[k] = nis
    out[k + 1] = 1.0 if fin else 0.0
    return nis if fin else math.nan


@njit(cache=True, nogil=True)
def _load_compensation(ell, alpha, z, thidx, nx):
    """``ParameterEKF``'s load compensation rule, compiled for the stream loop: after an
    update ``v = max(0, −f̂_a)``; ℓ drops to v at once and rises towards it by α."""
    fa = 0.0
    for j in range(thidx.shape[0]):
        if thidx[j] == 0:
            fa = z[nx + j]
    v = -fa
    if not v > 0.0:
        v = 0.0
    return v if v <= ell else ell + alpha * (v - ell)


@njit(cache=True, nogil=True)
def run_stream(t, Y, U, z, P, thidx, C, W, PhiS, QdS, didx, Z, SIG, NIS, INN):
    """The whole stream from a freshly reset filter in one compiled loop (z, P in place):
    sample 0 is an update only, sample k predicts over t[k] − t[k−1] with U[k−1] (Φ, Qd of
    the linear model from PhiS/QdS[didx[k]]), then updates; ℓ follows the load
    compensation rule after each update. Fills Z, SIG, NIS, INN row by row; returns (the
    number of samples done, ℓ): fewer than K at the first sample whose result is not finite."""
    K = t.shape[0]
    n = z.shape[0]
    ny = Y.shape[1]
    kind, rk4, van_loan, nx, s2, q, A, Bp, Bu, Ft, Qc, H, R, tmin, tmax, Phi_c, Qd_c = _unpack(C, n)
    substeps, Ts, alpha, bounded, wo = C[5], C[6], C[7], C[8] != 0.0, int(C[9])
    S = np.empty((ny, ny))
    ell = 0.0
    for k in range(K):
        if k > 0:
            dt = t[k] - t[k - 1]
            q[aj.ELL] = ell
            if kind == 0:
                Phi_c = PhiS[didx[k]]
                Qd_c = QdS[didx[k]]
            _predict_ws(kind, z, P, U[k - 1], dt, n_substeps(substeps, dt, Ts), rk4, q, A, Bp,
                        Bu, Ft, thidx, nx, Qc, s2, van_loan, Phi_c, Qd_c, W[:wo])
        nis, fin = joseph_update(z, P, Y[k], H, R, tmin, tmax, bounded, nx, W[wo:], INN[k], S)
        for i in range(n):
            Z[k, i] = z[i]
            SIG[k, i] = math.sqrt(max(P[i, i], 0.0))
        NIS[k] = nis
        if not fin:
            return k, ell
        if alpha > 0.0:
            ell = _load_compensation(ell, alpha, z, thidx, nx)
    return K, ell


# ----------------------------------------------------------------------- glue
def model_kind(model) -> str | None:
    """``soft`` / ``linear`` for the actuator models this backend computes, else None."""
    from ...models.actuator import LinearActuator, SoftActuator
    if type(model) is SoftActuator:
        return "soft"
    if type(model) is LinearActuator:
        return "linear"
    return None


class ActuatorNumba:
    """The compiled actuator backend for one :class:`FilterSpec` (see the module doc)."""

    name = "numba"

    def __init__(self, spec: FilterSpec):
        kind = model_kind(spec.model)
        if kind is None or not available():
            why = "numba is not installed" if not available() else \
                f"no compiled path for model {type(spec.model).__name__}"
            raise ValueError(f"backend: 'numba' requested but {why}")
        self.spec = spec
        self.kind = kind
        c, m = spec.config, spec.model
        n, nx, nt = spec.n, spec.nx, spec.nt
        self.thidx = np.asarray(spec.theta_idx, np.int64)
        x0, p0 = np.zeros(m.nx), np.zeros(m.np_)
        A, Bp, Bu = m.jacobians(x0, np.zeros(m.nu), p0)
        Cx, Cp = m.h_jacobians(x0, p0)
        H = np.hstack([Cx, Cp[:, spec.theta_idx]])
        nu, ny = Bu.shape[1], H.shape[0]
        Qc = np.zeros((n, n))
        Qc[:nx, :nx] = c.Q1
        Qc[nx:, nx:] = c.Q2 / spec.T
        q = np.zeros(_NQ)
        if kind == "soft":          # the closed forms take the parameters; A, Bp unused
            q[:] = aj.soft_param_array(m.params)
            A, Bp = np.zeros((nx, nx)), np.zeros((nx, 3))
        bounded = spec.bounded
        tmin = np.asarray(c.theta_min, float) if bounded else np.full(nt, -np.inf)
        tmax = np.asarray(c.theta_max, float) if bounded else np.full(nt, np.inf)
        wp = predict_ws_size(n, nu)
        hdr = [1.0 if kind == "soft" else 0.0, 1.0 if c.integrator == "rk4" else 0.0,
               1.0 if c.q_discretization == "van_loan" else 0.0, float(nx),
               float(c.input_noise_std) ** 2, float(c.substeps), float(spec.T),
               float(c.load_compensation), 1.0 if bounded else 0.0, float(wp), float(nu), float(ny)]
        assert len(hdr) == _HDR
        parts = [hdr, q, A, Bp, Bu, spec.Ftheta, Qc, H, c.R, tmin, tmax, np.zeros((n, n)),
                 np.zeros((n, n))]
        self.C = np.ascontiguousarray(np.concatenate([np.ravel(np.asarray(x, float)) for x in parts]))
        self.W = np.zeros(wp + joseph_ws_size(n, ny))
        self._phi_off = self.C.size - 2 * n * n
        self._phi_key = None
        self._n, self._nu, self._ny = n, nu, ny
        self._out = np.zeros(out_layout(n, ny)[-1])
        self._disc: dict = {}
        if kind == "linear":
            self._numpy = NumpyBackend(spec)
            self._z0, self._u0 = np.zeros(n), np.zeros(nu)
        self.step = self._make_step()
        self._warm()

    # ---------------------------------------------------------------- linear model: (Φ, Qd) per Δt
    def _linear_disc(self, dt: float):
        """(Φ, Qd) of the linear model for ``dt`` (constant F: the NumPy backend's
        discretisation, cached per Δt to 1e-12 s so the jitter of bag stamps does not
        recompute)."""
        key = round(float(dt), 12)
        got = self._disc.get(key)
        if got is None:
            Phi, Qd = self._numpy.discretization(self._z0, self._u0, float(dt))
            got = (np.ascontiguousarray(Phi), np.ascontiguousarray(Qd))
            if len(self._disc) > 64:
                self._disc.clear()
            self._disc[key] = got
        return got

    def _set_linear_disc(self, dt: float) -> None:
        key = round(float(dt), 12)
        if key != self._phi_key:
            Phi, Qd = self._linear_disc(dt)
            n2 = self._n * self._n
            o = self._phi_off
            self.C[o:o + n2] = Phi.ravel()
            self.C[o + n2:o + 2 * n2] = Qd.ravel()
            self._phi_key = key

    # ---------------------------------------------------------------- protocol
    def _make_step(self):
        thidx, C, W, kernel = self.thidx, self.C, self.W, step_packed
        if self.kind == "soft":
            def step(z, P, u, un, y, dt, predict, ell, out):
                return kernel(z, P, u, un, y, dt, predict, ell, thidx, C, W, out)
        else:
            set_disc = self._set_linear_disc

            def step(z, P, u, un, y, dt, predict, ell, out):
                if predict:
                    set_disc(dt)
                return kernel(z, P, u, un, y, dt, predict, ell, thidx, C, W, out)
        return step

    def _warm(self) -> None:
        """Load the compiled per-step kernel now (numba's cache load takes ~0.5 s on first
        use in a process) with one step on scratch data, so that the first real sample is not
        delayed by it (a node would otherwise queue samples behind it)."""
        n, nu, ny = self._n, self._nu, self._ny
        step_packed(np.zeros(n), np.eye(n), np.zeros(nu), np.zeros(nu), np.zeros(ny),
                    float(self.spec.T), True, 0.0, self.thidx, self.C, self.W, self._out)

    def predict(self, z, P, u, dt, ell=0.0):
        z = np.array(z, float)
        P = np.array(P, float)
        if self.kind == "linear":
            self._set_linear_disc(dt)
        predict_packed(z, P, np.ascontiguousarray(u, float), float(dt), float(ell), self.thidx,
                       self.C, self.W)
        return z, P

    def update(self, z, P, y, ell=0.0):
        z = np.array(z, float)
        P = np.array(P, float)
        out = self._out
        u = np.zeros(self._nu)
        step_packed(z, P, u, u, np.ascontiguousarray(y, float), 1.0, False, float(ell),
                    self.thidx, self.C, self.W, out)
        sz, ss, sr, sS, i_nis, i_flag, _ = out_layout(self._n, self._ny)
        if out[i_flag] == -1.0:
            raise ValueError("measurement contains NaN or inf")
        return z, P, out[sr].copy(), out[sS].reshape(self._ny, self._ny), float(out[i_nis])

    def run(self, t, Y, U, z, P):
        """:func:`run_stream` over clean arrays (checked by the caller: finite, sizes, time
        increasing): (Z, SIG, NIS, INN, ℓ), or None when a result is not finite (z, P then
        hold the state at that sample: the caller restores its copy)."""
        K, n = t.shape[0], self._n
        d = np.diff(t)
        if self.kind == "linear" and d.size:
            keys, didx = np.unique(np.round(d, 12), return_inverse=True)
            PhiS = np.empty((len(keys), n, n))
            QdS = np.empty((len(keys), n, n))
            first = {}
            for k, j in enumerate(didx):
                first.setdefault(int(j), k)
            for j, k in first.items():   # the first dt of each key, as the per-step cache does
                PhiS[j], QdS[j] = self._linear_disc(float(d[k]))
            didx = np.concatenate([[0], didx]).astype(np.int64)
        else:
            PhiS = QdS = np.zeros((1, n, n))
            didx = np.zeros(K, np.int64)
        Z = np.empty((K, n))
        SIG = np.empty((K, n))
        NIS = np.empty(K)
        INN = np.empty((K, self._ny))
        done, ell = run_stream(t, Y, U, z, P, self.thidx, self.C, self.W, PhiS, QdS, didx, Z, SIG,
                               NIS, INN)
        if done < K:
            return None
        return Z, SIG, NIS, INN, float(ell)


# the cached kernels above inline actuator_jit's and numba_kernels' functions: their on-disk
# cache is bound to the bytes of those files and this one (an edit of any recompiles them)
_jit_guard(globals())
