"""Compiled fast path of :class:`~fdi_ros.estimation.ekf.ParameterEKF` for the actuator models.

Selected by ``backend`` in :class:`EKFConfig` (``numpy`` = the plain path, the default;
``numba`` = this path, an error when numba or the model is missing; ``auto`` = this path
when it can be used). It computes the same equations as the plain path in numba kernels:
RK4/Euler sub-steps of ``[f(x,u,θ); Fθθ]`` with the soft model's closed forms
(:mod:`fdi_ros.models.actuator_jit`), ``F`` from the analytic Jacobians, and Φ and the ZOH
input map Γ from one matrix exponential of ``[[F, B_u],[0, 0]]·Δt`` (the plain path takes Φ
from the Van Loan block, which is the same matrix) by Padé scaling and squaring (Higham
2005, orders 3–13) instead of scipy's ``expm``; then ``P⁻ = ΦPΦᵀ + Qd`` and the Joseph-form
update with a small LU solve. For the linear model F is constant, so Φ, Γ and Qd are
computed once per Δt with scipy exactly as the plain path does and cached. The results
equal the plain path's to rounding (``test/test_fast_equivalence.py`` checks 1e-9 on the
shipped bags); bounds on θ (estimate projection) fall back to the plain update, and the
NIS guard, checks and :class:`StepResult` stay in ``ParameterEKF.step``.
"""
from __future__ import annotations

import math

import numpy as np

from ..models import actuator_jit as aj
from ..models.actuator_jit import njit

BACKENDS = ("numpy", "numba", "auto")


# ----------------------------------------------------------------------- small dense kernels
@njit(cache=True, nogil=True)
def _matmul(A, B):
    n, m = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                C[i, j] += a * B[k, j]
    return C


@njit(cache=True, nogil=True)
def _lu_solve(A, B):
    """Solve A X = B (A n×n, B n×m) by LU with partial pivoting; A, B are copied."""
    n = A.shape[0]
    m = B.shape[1]
    LU = A.copy()
    X = B.copy()
    for k in range(n):
        piv = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            v = abs(LU[i, k])
            if v > big:
                big = v
                piv = i
        if piv != k:
            for j in range(n):
                t = LU[k, j]
                LU[k, j] = LU[piv, j]
                LU[piv, j] = t
            for j in range(m):
                t = X[k, j]
                X[k, j] = X[piv, j]
                X[piv, j] = t
        d = LU[k, k]
        for i in range(k + 1, n):
            f = LU[i, k] / d
            if f != 0.0:
                LU[i, k] = f
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
                for j in range(m):
                    X[i, j] -= f * X[k, j]
    for k in range(n - 1, -1, -1):
        d = LU[k, k]
        for j in range(m):
            s = X[k, j]
            for i in range(k + 1, n):
                s -= LU[k, i] * X[i, j]
            X[k, j] = s / d
    return X


_B3 = ((120., 60., 12., 1.))
_B5 = ((30240., 15120., 3360., 420., 30., 1.))
_B7 = ((17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.))
_B9 = ((17643225600., 8821612800., 2075673600., 302702400., 30270240., 2162160.,
                110880., 3960., 90., 1.))
_B13 = ((64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800.,
                 129060195264000., 10559470521600., 670442572800., 33522128640., 1323241920.,
                 40840800., 960960., 16380., 182., 1.))
_THETA = ((1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                   2.097847961257068e0, 5.371920351148152e0))


@njit(cache=True, nogil=True)
def _norm1(A):
    n, m = A.shape
    best = 0.0
    for j in range(m):
        s = 0.0
        for i in range(n):
            s += abs(A[i, j])
        if s > best:
            best = s
    return best


_ELL_C = ((100800., 10059033600., 4487938430976000., 5914384781877411840000.,
                   113250775606021113483283660800000000.))


@njit(cache=True, nogil=True)
def _ell(A, nrmA, m, cm):
    """Al-Mohy–Higham ℓ: extra squarings needed for backward-error safety (order m)."""
    n = A.shape[0]
    if nrmA == 0.0:
        return 0
    v = np.ones(n)
    for _ in range(2 * m + 1):  # ‖|A|^(2m+1)‖₁ = max(1ᵀ|A|^(2m+1))
        w = np.zeros(n)
        for i in range(n):
            vi = v[i]
            for j in range(n):
                w[j] += vi * abs(A[i, j])
        v = w
    an = 0.0
    for j in range(n):
        if v[j] > an:
            an = v[j]
    if an == 0.0:
        return 0
    alpha = an / (nrmA * cm)
    val = int(math.ceil(math.log2(alpha / 2.0 ** -53) / (2 * m)))
    return max(val, 0)


@njit(cache=True, nogil=True)
def expm_pade(A):
    """Matrix exponential, Al-Mohy & Higham (2009) scaling and squaring with Padé orders
    3–13 and exact 1-norms of A², A⁴, A⁶, A⁸, A¹⁰ (the algorithm scipy's ``expm`` follows)."""
    n = A.shape[0]
    eye = np.eye(n)
    nrmA = _norm1(A)
    A2 = _matmul(A, A)
    A4 = _matmul(A2, A2)
    A6 = _matmul(A4, A2)
    d4 = _norm1(A4) ** 0.25
    d6 = _norm1(A6) ** (1.0 / 6.0)
    eta1 = max(d4, d6)
    if eta1 < _THETA[0] and _ell(A, nrmA, 3, _ELL_C[0]) == 0:
        b3 = _B3
        U = _matmul(A, b3[3] * A2 + b3[1] * eye)
        V = b3[2] * A2 + b3[0] * eye
        return _lu_solve(V - U, V + U)
    eta2 = max(d4, d6)
    if eta2 < _THETA[1] and _ell(A, nrmA, 5, _ELL_C[1]) == 0:
        b5 = _B5
        U = _matmul(A, b5[5] * A4 + b5[3] * A2 + b5[1] * eye)
        V = b5[4] * A4 + b5[2] * A2 + b5[0] * eye
        return _lu_solve(V - U, V + U)
    A8 = _matmul(A4, A4)
    d8 = _norm1(A8) ** 0.125
    eta3 = max(d6, d8)
    if eta3 < _THETA[2] and _ell(A, nrmA, 7, _ELL_C[2]) == 0:
        b7 = _B7
        U = _matmul(A, b7[7] * A6 + b7[5] * A4 + b7[3] * A2 + b7[1] * eye)
        V = b7[6] * A6 + b7[4] * A4 + b7[2] * A2 + b7[0] * eye
        return _lu_solve(V - U, V + U)
    if eta3 < _THETA[3] and _ell(A, nrmA, 9, _ELL_C[3]) == 0:
        b9 = _B9
        U = _matmul(A, b9[9] * A8 + b9[7] * A6 + b9[5] * A4 + b9[3] * A2 + b9[1] * eye)
        V = b9[8] * A8 + b9[6] * A6 + b9[4] * A4 + b9[2] * A2 + b9[0] * eye
        return _lu_solve(V - U, V + U)
    d10 = _norm1(_matmul(A4, A6)) ** 0.1
    eta4 = max(d8, d10)
    eta5 = min(eta3, eta4)
    if eta5 == 0.0:
        s = 0
    else:
        s = max(int(math.ceil(math.log2(eta5 / 4.25))), 0)
    sc = 2.0 ** -s
    s = s + _ell(A * sc, nrmA * sc, 13, _ELL_C[4])
    B = A * 2.0 ** -s
    B2 = A2 * 2.0 ** (-2 * s)
    B4 = A4 * 2.0 ** (-4 * s)
    B6 = A6 * 2.0 ** (-6 * s)
    b13 = _B13
    U2 = _matmul(B6, b13[13] * B6 + b13[11] * B4 + b13[9] * B2)
    U = _matmul(B, U2 + b13[7] * B6 + b13[5] * B4 + b13[3] * B2 + b13[1] * eye)
    V2 = _matmul(B6, b13[12] * B6 + b13[10] * B4 + b13[8] * B2)
    V = V2 + b13[6] * B6 + b13[4] * B4 + b13[2] * B2 + b13[0] * eye
    R = _lu_solve(V - U, V + U)
    for _ in range(s):
        R = _matmul(R, R)
    return R


@njit(cache=True, nogil=True)
def _propagate(P, Phi, Qd):
    """0.5 (M + Mᵀ) with M = Φ P Φᵀ + Qd."""
    M = _matmul(_matmul(Phi, P), Phi.T.copy()) + Qd
    return 0.5 * (M + M.T)


# ----------------------------------------------------------------------- model right-hand sides
@njit(cache=True, nogil=True)
def _aug_soft(z, u0, q, Ft, thidx, nx, out):
    n = z.shape[0]
    p0 = 0.0
    p2 = 0.0
    for j in range(n - nx):
        if thidx[j] == 0:
            p0 = z[nx + j]
        elif thidx[j] == 2:
            p2 = z[nx + j]
    aj.soft_f(z, 0, u0, p0, p2, q, out, 0)
    for j in range(n - nx):
        out[nx + j] = Ft[j] * z[nx + j]


@njit(cache=True, nogil=True)
def _aug_linear(z, u, A, Bp, Bu, Ft, thidx, nx, out):
    n = z.shape[0]
    npar = Bp.shape[1]
    p = np.zeros(npar)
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
def _integrate(kind, z, u, dt, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx):
    n = z.shape[0]
    h = dt / nsteps
    x = z.copy()
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    for _ in range(nsteps):
        if kind == 1:
            _aug_soft(x, u[0], q, Ft, thidx, nx, k1)
        else:
            _aug_linear(x, u, A, Bp, Bu, Ft, thidx, nx, k1)
        if not rk4:
            for i in range(n):
                x[i] = x[i] + h * k1[i]
            continue
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k2)
        else:
            _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k2)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k3)
        else:
            _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k3)
        for i in range(n):
            tmp[i] = x[i] + h * k3[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k4)
        else:
            _aug_linear(tmp, u, A, Bp, Bu, Ft, thidx, nx, k4)
        c = h / 6.0
        for i in range(n):
            x[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return x


# ----------------------------------------------------------------------- predict / update
@njit(cache=True, nogil=True)
def _soft_disc(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan):
    """(Φ, Qd) of the soft model linearised at z (the plain path's equations)."""
    n = z.shape[0]
    nu = Bu.shape[1]
    nt = n - nx
    A = np.zeros((nx, nx))
    Bp = np.zeros((nx, 3))
    p0 = 0.0
    for j in range(nt):
        if thidx[j] == 0:
            p0 = z[nx + j]
    aj.soft_jacobians(z, p0, q, A, Bp)
    F = np.zeros((n, n))
    Phi = np.empty((n, n))
    Qd = np.empty((n, n))
    for i in range(nx):
        for j in range(nx):
            F[i, j] = A[i, j]
        for j in range(nt):
            F[i, nx + j] = Bp[i, thidx[j]]
    for j in range(nt):
        F[nx + j, nx + j] = Ft[j]
    if van_loan:
        M = np.zeros((2 * n, 2 * n))
        for i in range(n):
            for j in range(n):
                M[i, j] = -F[i, j] * dt
                M[i, n + j] = Qc[i, j] * dt
                M[n + i, n + j] = F[j, i] * dt
        E1 = expm_pade(M)
        Phi = E1[n:, n:].T.copy()
        Qd = _matmul(Phi, E1[:n, n:].copy())
    if s2 > 0.0:
        G = np.zeros((n + nu, n + nu))
        for i in range(n):
            for j in range(n):
                G[i, j] = F[i, j] * dt
        for i in range(nx):
            for j in range(nu):
                G[i, n + j] = Bu[i, j] * dt
        E = expm_pade(G)
        Gam = E[:n, n:].copy()
        if not van_loan:
            Phi = E[:n, :n].copy()
            Qd = Qc * dt
        Qd = Qd + s2 * _matmul(Gam, Gam.T.copy())
    elif not van_loan:
        Phi = expm_pade(F * dt)
        Qd = Qc * dt
    return Phi, Qd


@njit(cache=True, nogil=True)
def predict_soft(z, P, u, dt, nsteps, rk4, q, Ft, thidx, nx, Qc, Bu, s2, van_loan):
    """One soft-model prediction: returns (z⁻, P⁻)."""
    Phi, Qd = _soft_disc(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan)
    A0 = np.zeros((1, 1))
    zn = _integrate(1, z, u, dt, nsteps, rk4, q, A0, A0, A0, Ft, thidx, nx)
    return zn, _propagate(P, Phi, Qd)


@njit(cache=True, nogil=True)
def step_kernel(kind, z, P, u, dt, predict, nsteps, rk4, y, q, A, Bp, Bu, Ft, thidx, nx,
                Qc, s2, van_loan, Phi_c, Qd_c, H, R):
    """Predict (when ``predict``) with the previous command ``u`` over ``dt``, then update
    with ``y``: (z⁺, copy of z⁺, P⁺, r, S, NIS, σ)."""
    if predict:
        if kind == 1:
            Phi, Qd = _soft_disc(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan)
        else:
            Phi = Phi_c
            Qd = Qd_c
        z = _integrate(kind, z, u, dt, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx)
        P = _propagate(P, Phi, Qd)
    zn, Pn, r, S, nis = update_linear_h(z, P, y, H, R)
    n = zn.shape[0]
    sig = np.empty(n)
    for i in range(n):
        sig[i] = math.sqrt(max(Pn[i, i], 0.0))
    return zn, zn.copy(), Pn, r, S, nis, sig


@njit(cache=True, nogil=True)
def predict_linear(z, P, u, dt, nsteps, rk4, A, Bp, Bu, Ft, thidx, nx, Phi, Qd):
    """One linear-model prediction with a cached (Φ, Qd): returns (z⁻, P⁻)."""
    q0 = np.zeros(1)
    zn = _integrate(0, z, u, dt, nsteps, rk4, q0, A, Bp, Bu, Ft, thidx, nx)
    return zn, _propagate(P, Phi, Qd)


@njit(cache=True, nogil=True)
def update_linear_h(z, P, y, H, R):
    """Joseph-form update for a measurement linear in z (``h = H z``): (z⁺, P⁺, r, S, NIS)."""
    n = z.shape[0]
    ny = y.shape[0]
    r = np.empty(ny)
    for i in range(ny):
        s = 0.0
        for j in range(n):
            s += H[i, j] * z[j]
        r[i] = y[i] - s
    PHt = _matmul(P, H.T.copy())
    S = _matmul(H, PHt) + R
    S = 0.5 * (S + S.T)
    K = _lu_solve(S, PHt.T.copy()).T.copy()
    zn = z.copy()
    for i in range(n):
        s = 0.0
        for j in range(ny):
            s += K[i, j] * r[j]
        zn[i] += s
    IKH = np.eye(n) - _matmul(K, H)
    M = _matmul(_matmul(IKH, P), IKH.T.copy()) + _matmul(_matmul(K, R), K.T.copy())
    Pn = 0.5 * (M + M.T)
    w = _lu_solve(S, r.reshape(ny, 1).copy())
    nis = 0.0
    for i in range(ny):
        nis += r[i] * w[i, 0]
    return zn, Pn, r, S, nis


# ----------------------------------------------------------------------- glue
class FastPath:
    """Per-filter constants and the calls the ``ParameterEKF`` hooks make."""

    def __init__(self, ekf, kind: str):
        from scipy.linalg import expm

        self._expm = expm
        self.ekf = ekf
        c = ekf.config
        m = ekf.model
        self.kind = kind
        self.nx = int(ekf.nx)
        self.thidx = np.asarray(ekf.theta_idx, np.int64)
        self.Ft = np.asarray(ekf.Ftheta, float)
        self.rk4 = c.integrator == "rk4"
        n = ekf.n
        Qc = np.zeros((n, n))
        Qc[: self.nx, : self.nx] = c.Q1
        Qc[self.nx:, self.nx:] = c.Q2 / ekf.T
        self.Qc = Qc
        self.s2 = float(c.input_noise_std) ** 2
        self.van_loan = c.q_discretization == "van_loan"
        x0 = np.zeros(m.nx)
        p0 = np.zeros(m.np_)
        A, Bp, Bu = m.jacobians(x0, np.zeros(m.nu), p0)
        self.Bu = np.ascontiguousarray(Bu, float)
        self._dummy = np.zeros((1, 1))
        if kind == "linear":
            self.A = np.ascontiguousarray(A, float)
            self.Bp = np.ascontiguousarray(Bp, float)
            self._disc: dict = {}
            self.q = np.zeros(1)
        else:
            self.q = aj.soft_param_array(m.params)
            self.A = self.Bp = self._dummy
        Cx, Cp = m.h_jacobians(x0, p0)
        self.H = np.ascontiguousarray(np.hstack([Cx, Cp[:, ekf.theta_idx]]), float)
        self.R = np.ascontiguousarray(c.R, float)
        self._bounded = c.theta_min is not None and (
            np.any(np.isfinite(c.theta_min)) or np.any(np.isfinite(np.asarray(c.theta_max))))

    def _nsteps(self, dt: float) -> int:
        # the plain path's rule (ParameterEKF.predict)
        return max(1, int(math.ceil(self.ekf.config.substeps * dt / self.ekf.T - 1e-9)))

    def _linear_disc(self, dt: float):
        """(Φ, Qd) of the linear model for ``dt``, computed as the plain path does (scipy)."""
        key = round(float(dt), 12)  # jitter of bag stamps (1e-15 s) does not recompute
        got = self._disc.get(key)
        if got is not None:
            return got
        ekf, c, expm = self.ekf, self.ekf.config, self._expm
        n, nx, nu = ekf.n, self.nx, self.Bu.shape[1]
        F = np.zeros((n, n))
        F[:nx, :nx] = self.A
        F[:nx, nx:] = self.Bp[:, ekf.theta_idx]
        F[nx:, nx:] = np.diag(ekf.Ftheta)
        Qc = self.Qc
        if self.van_loan or self.s2 > 0:
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n] = -F
            M[:n, n:] = Qc
            M[n:, n:] = F.T
            E1 = expm(M * dt)
            Phi = E1[n:2 * n, n:2 * n].T
            Qd = Phi @ E1[:n, n:2 * n] if self.van_loan else Qc * dt
            if self.s2 > 0:
                G = np.zeros((n + nu, n + nu))
                G[:n, :n] = F
                G[:n, n:] = np.vstack([self.Bu, np.zeros((ekf.nt, nu))])
                Gamma = expm(G * dt)[:n, n:]
                Qd = Qd + (c.input_noise_std ** 2) * (Gamma @ Gamma.T)
        else:
            Phi = expm(F * dt)
            Qd = Qc * dt
        got = (np.ascontiguousarray(Phi), np.ascontiguousarray(Qd))
        if len(self._disc) > 64:
            self._disc.clear()
        self._disc[key] = got
        return got

    def predict(self, u, dt: float) -> None:
        ekf = self.ekf
        u = np.asarray(u, float)
        dt = float(dt)
        ns = self._nsteps(dt)
        if self.kind == "soft":
            ekf.z, ekf.P = predict_soft(ekf.z, ekf.P, u, dt, ns, self.rk4, self.q, self.Ft,
                                        self.thidx, self.nx, self.Qc, self.Bu, self.s2,
                                        self.van_loan)
        else:
            Phi, Qd = self._linear_disc(dt)
            ekf.z, ekf.P = predict_linear(ekf.z, ekf.P, u, dt, ns, self.rk4, self.A, self.Bp,
                                          self.Bu, self.Ft, self.thidx, self.nx, Phi, Qd)

    def step(self, t, y, u):
        """``ParameterEKF.step`` in one compiled call, or None when the plain step must run
        (bounds on θ). Same checks and errors (they are delegated to ``ParameterEKF._check``
        whenever an input looks wrong), same guard (``ParameterEKF._guard``), same result."""
        if self._bounded:
            return None
        from .ekf import RejectedSample, StepResult
        ekf = self.ekf
        m = ekf.model
        ya = np.asarray(y, dtype=float) if isinstance(y, np.ndarray) else None
        ua = np.asarray(u, dtype=float) if isinstance(u, np.ndarray) else None
        if (ya is None or ua is None or ya.ndim != 1 or ua.ndim != 1 or ya.shape[0] != m.ny
                or ua.shape[0] != m.nu
                or not math.isfinite(sum(ya.tolist()) + sum(ua.tolist()))):
            ya = ekf._check("measurement", y, m.ny)   # raises RejectedSample when wrong
            ua = ekf._check("command", u, m.nu)
        if not math.isfinite(t):
            raise RejectedSample(f"time stamp {t!r} is not finite")
        was_reset = ekf.t is None
        dt = 1.0
        if not was_reset:
            dt = t - ekf.t
            if not dt > 0:
                raise RejectedSample(f"time stamp {t:.6f} s is not after the previous one ({ekf.t:.6f} s)")
            dt = float(dt)
        if self.kind == "soft":
            kind, Phi, Qd = 1, self._dummy, self._dummy
        else:
            kind = 0
            Phi, Qd = self._linear_disc(dt) if not was_reset else (self._dummy, self._dummy)
        up = ekf.u if not was_reset else ua
        ekf.z, z, ekf.P, r, S, nis, sigma = step_kernel(
            kind, ekf.z, ekf.P, up, dt, not was_reset, self._nsteps(dt), self.rk4, ya,
            self.q, self.A, self.Bp, self.Bu, self.Ft, self.thidx, self.nx, self.Qc, self.s2,
            self.van_loan, Phi, Qd, self.H, self.R)
        nis = float(nis)
        ekf.t = float(t)
        ekf.u = ua
        ekf.steps += 1
        tripped = ekf._guard(nis)
        if tripped:
            z = ekf.z.copy()
            sigma = np.sqrt(np.maximum(np.diag(ekf.P), 0.0))
        return StepResult(t=float(t), z=z, sigma=sigma, innovation=r, S=S, nis=nis,
                          names=ekf.names, output_names=ekf.output_names, reset=was_reset,
                          guard_tripped=tripped)

    def update(self, y):
        """(r, S, NIS), or None when the plain update must run (bounds on θ)."""
        if self._bounded:
            return None
        ekf = self.ekf
        ekf.z, ekf.P, r, S, nis = update_linear_h(ekf.z, ekf.P, np.asarray(y, float), self.H, self.R)
        return r, S, float(nis)


def supported_kind(ekf) -> str | None:
    """The fast model kind for this filter (``linear``/``soft``) or None."""
    from ..models.actuator import LinearActuator, SoftActuator
    from .ekf import ParameterEKF

    cls = type(ekf)
    if cls.predict is not ParameterEKF.predict or cls.update is not ParameterEKF.update:
        return None  # a subclass (the UKF) with its own predict/update
    m = ekf.model
    if type(m) is SoftActuator:
        return "soft"
    if type(m) is LinearActuator:
        return "linear"
    return None


def attach(ekf):
    """The :class:`FastPath` for ``ekf`` per ``config.backend``, or None (plain path)."""
    backend = getattr(ekf.config, "backend", "numpy")
    if backend == "numpy":
        return None
    kind = supported_kind(ekf)
    if kind is None or not aj.available():
        if backend == "numba":
            why = "numba is not installed" if not aj.available() else \
                f"no compiled path for model {type(ekf.model).__name__} in {type(ekf).__name__}"
            raise ValueError(f"backend: 'numba' requested but {why}")
        return None
    return FastPath(ekf, kind)
