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
from .jit_cache import guard as _jit_guard

BACKENDS = ("numpy", "numba", "auto")
_F8 = np.dtype(np.float64)
_ND = np.ndarray
_new = object.__new__
_ekf = None   # fdi_ros.estimation.ekf, bound by FastPath (circular import)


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
    """Solve A X = B (A n×n, B n×m) by LU with partial pivoting; A, B are not modified
    (:func:`_lu_solve_ws` into fresh buffers)."""
    LU = np.empty_like(A)
    X = np.empty((A.shape[0], B.shape[1]))
    _lu_solve_ws(A, B, LU, X)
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


# ----------------------------------------------------------------------- preallocated kernels
# The per-step and whole-stream kernels below take every temporary from one flat workspace
# ``W`` and write every output into preallocated arrays: no allocation, no array boxing per
# step. They compute the functions above (same algorithms, same operation order); matrix
# products skip zero left-hand entries (the augmented matrices are block-triangular and
# sparse), which changes no result.
@njit(cache=True, nogil=True)
def _take(W, o, r, c):
    return W[o:o + r * c].reshape((r, c)), o + r * c


@njit(cache=True, nogil=True)
def _mm(A, B, C):
    """C = A @ B (C preallocated, not aliasing A or B)."""
    n, m = A.shape
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(p):
                    C[i, j] += a * B[k, j]


@njit(cache=True, nogil=True)
def _mm_blk(A, B, C, ns):
    """C = A @ B (m×m, C not aliasing A or B) for matrices whose rows ≥ ns hold at most their
    diagonal entry (the augmented ``[[F, B_u], [0, 0]]·Δt``, its powers, Padé terms and
    exponential keep that form): :func:`_mm` without the terms that are products with those
    rows' structural zeros. The same nonzero terms in the same order, so the same C (a zero
    term only added ``+0.0``); ``ns = m`` is :func:`_mm`."""
    m = A.shape[0]
    for i in range(ns):
        for j in range(m):
            C[i, j] = 0.0
        for k in range(ns):
            a = A[i, k]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[k, j]
        for k in range(ns, m):
            a = A[i, k]
            if a != 0.0:
                C[i, k] += a * B[k, k]
    for i in range(ns, m):
        for j in range(m):
            C[i, j] = 0.0
        a = A[i, i]
        if a != 0.0:
            C[i, i] += a * B[i, i]


@njit(cache=True, nogil=True)
def _mm_bt(A, B, C):
    """C = A @ Bᵀ (same summation order as ``_matmul(A, B.T)``)."""
    n, m = A.shape
    p = B.shape[0]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(p):
                    C[i, j] += a * B[j, k]


@njit(cache=True, nogil=True)
def _lu_solve_ws(A, B, LU, X):
    """X = A⁻¹ B by LU with partial pivoting (``_lu_solve`` into buffers): the block solver
    with every row a pivot row (``ns = n``), the same operations."""
    _lu_solve_blk(A, B, LU, X, A.shape[0])


@njit(cache=True, nogil=True)
def _lu_solve_blk(A, B, LU, X, ns):
    """:func:`_lu_solve_ws` for an A whose rows ≥ ns hold at most their diagonal entry (as in
    :func:`_mm_blk`): those rows are never pivots and need no elimination, their back
    substitution is one division; the same operations on the other entries, so the same X."""
    n = A.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            LU[i, j] = A[i, j]
        for j in range(m):
            X[i, j] = B[i, j]
    for k in range(ns):
        piv = k
        big = abs(LU[k, k])
        for i in range(k + 1, ns):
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
        for i in range(k + 1, ns):
            f = LU[i, k] / d
            if f != 0.0:
                LU[i, k] = f
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
                for j in range(m):
                    X[i, j] -= f * X[k, j]
    for k in range(n - 1, ns - 1, -1):
        d = LU[k, k]
        for j in range(m):
            X[k, j] = X[k, j] / d
    for k in range(ns - 1, -1, -1):
        d = LU[k, k]
        for j in range(m):
            s = X[k, j]
            for i in range(k + 1, n):
                s -= LU[k, i] * X[i, j]
            X[k, j] = s / d


@njit(cache=True, nogil=True)
def _ell_ws(A, scale, nrmA, m, cm, v, w):
    """``_ell(A·scale, nrmA, m, cm)`` with work vectors v, w."""
    n = A.shape[0]
    if nrmA == 0.0:
        return 0
    for i in range(n):
        v[i] = 1.0
    for _ in range(2 * m + 1):
        for j in range(n):
            w[j] = 0.0
        for i in range(n):
            vi = v[i]
            for j in range(n):
                w[j] += vi * abs(A[i, j] * scale)
        for j in range(n):
            v[j] = w[j]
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
def _pade_low(A, Pw, b, p, T1, U, V, R, LU, ns):
    """Padé order p ∈ {3,5,7,9} from the even powers Pw[0]=I, Pw[1]=A², …: R = e^A."""
    m = A.shape[0]
    h = (p - 1) // 2
    for i in range(m):
        for j in range(m):
            su = b[p] * Pw[h, i, j]
            sv = b[p - 1] * Pw[h, i, j]
            for k in range(h - 1, -1, -1):
                su = su + b[2 * k + 1] * Pw[k, i, j]
                sv = sv + b[2 * k] * Pw[k, i, j]
            T1[i, j] = su
            V[i, j] = sv
    _mm_blk(A, T1, U, ns)
    for i in range(m):
        for j in range(m):
            T1[i, j] = V[i, j] - U[i, j]
            V[i, j] = V[i, j] + U[i, j]
    _lu_solve_blk(T1, V, LU, R, ns)


@njit(cache=True, nogil=True)
def expm_ws(A, R, W, ns):
    """R = e^A: :func:`expm_pade` (Al-Mohy & Higham 2009) with every temporary in the flat
    workspace W; rows ≥ ns of A hold at most their diagonal entry (``ns = m``: a general A),
    the products skip the zeros that follow from that (:func:`_mm_blk`: the same values). The
    workspace W (at least ``12·m² + 2·m`` floats for A m×m)."""
    m = A.shape[0]
    mm = m * m
    Pw = W[0:5 * mm].reshape((5, m, m))   # I, A², A⁴, A⁶, A⁸
    o = 5 * mm
    T1, o = _take(W, o, m, m)
    T2, o = _take(W, o, m, m)
    U, o = _take(W, o, m, m)
    V, o = _take(W, o, m, m)
    LU, o = _take(W, o, m, m)
    S2, o = _take(W, o, m, m)
    v = W[o:o + m]
    w = W[o + m:o + 2 * m]
    for i in range(m):
        for j in range(m):
            Pw[0, i, j] = 0.0
        Pw[0, i, i] = 1.0
    A2 = Pw[1]
    A4 = Pw[2]
    A6 = Pw[3]
    A8 = Pw[4]
    nrmA = _norm1(A)
    _mm_blk(A, A, A2, ns)
    _mm_blk(A2, A2, A4, ns)
    _mm_blk(A4, A2, A6, ns)
    d4 = _norm1(A4) ** 0.25
    d6 = _norm1(A6) ** (1.0 / 6.0)
    eta1 = max(d4, d6)
    if eta1 < _THETA[0] and _ell_ws(A, 1.0, nrmA, 3, _ELL_C[0], v, w) == 0:
        _pade_low(A, Pw, _B3, 3, T1, U, V, R, LU, ns)
        return
    if eta1 < _THETA[1] and _ell_ws(A, 1.0, nrmA, 5, _ELL_C[1], v, w) == 0:
        _pade_low(A, Pw, _B5, 5, T1, U, V, R, LU, ns)
        return
    _mm_blk(A4, A4, A8, ns)
    d8 = _norm1(A8) ** 0.125
    eta3 = max(d6, d8)
    if eta3 < _THETA[2] and _ell_ws(A, 1.0, nrmA, 7, _ELL_C[2], v, w) == 0:
        _pade_low(A, Pw, _B7, 7, T1, U, V, R, LU, ns)
        return
    if eta3 < _THETA[3] and _ell_ws(A, 1.0, nrmA, 9, _ELL_C[3], v, w) == 0:
        _pade_low(A, Pw, _B9, 9, T1, U, V, R, LU, ns)
        return
    _mm_blk(A4, A6, T1, ns)
    d10 = _norm1(T1) ** 0.1
    eta4 = max(d8, d10)
    eta5 = min(eta3, eta4)
    if eta5 == 0.0:
        s = 0
    else:
        s = max(int(math.ceil(math.log2(eta5 / 4.25))), 0)
    sc = 2.0 ** -s
    s = s + _ell_ws(A, sc, nrmA * sc, 13, _ELL_C[4], v, w)
    c1 = 2.0 ** -s
    c2 = 2.0 ** (-2 * s)
    c4 = 2.0 ** (-4 * s)
    c6 = 2.0 ** (-6 * s)
    b = _B13
    # B = A·c1 → U; B2, B4, B6 scaled on the fly
    for i in range(m):
        for j in range(m):
            b2 = A2[i, j] * c2
            b4 = A4[i, j] * c4
            b6 = A6[i, j] * c6
            T1[i, j] = b[13] * b6 + b[11] * b4 + b[9] * b2          # for U2
            T2[i, j] = b[12] * b6 + b[10] * b4 + b[8] * b2          # for V2
            S2[i, j] = b6
            LU[i, j] = A[i, j] * c1
    _mm_blk(S2, T1, U, ns)      # U2
    _mm_blk(S2, T2, V, ns)      # V2
    for i in range(m):
        for j in range(m):
            b2 = A2[i, j] * c2
            b4 = A4[i, j] * c4
            b6 = S2[i, j]
            T1[i, j] = U[i, j] + b[7] * b6 + b[5] * b4 + b[3] * b2 + b[1] * Pw[0, i, j]
            V[i, j] = V[i, j] + b[6] * b6 + b[4] * b4 + b[2] * b2 + b[0] * Pw[0, i, j]
    _mm_blk(LU, T1, U, ns)      # U = B·(…)
    for i in range(m):
        for j in range(m):
            T1[i, j] = V[i, j] - U[i, j]
            T2[i, j] = V[i, j] + U[i, j]
    src = R
    dst = S2
    if s % 2 == 1:   # squarings ping-pong between R and S2; end in R
        src = S2
        dst = R
    _lu_solve_blk(T1, T2, LU, src, ns)
    for _ in range(s):
        _mm_blk(src, src, dst, ns)
        tmp = src
        src = dst
        dst = tmp


@njit(cache=True, nogil=True)
def _integrate_ws(kind, z, u, dt, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx, k1, k2, k3, k4, tmp, p):
    """``_integrate`` in place on z with work vectors."""
    n = z.shape[0]
    h = dt / nsteps
    x = z
    for _ in range(nsteps):
        if kind == 1:
            _aug_soft(x, u[0], q, Ft, thidx, nx, k1)
        else:
            _aug_linear_ws(x, u, A, Bp, Bu, Ft, thidx, nx, k1, p)
        if not rk4:
            for i in range(n):
                x[i] = x[i] + h * k1[i]
            continue
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k2)
        else:
            _aug_linear_ws(tmp, u, A, Bp, Bu, Ft, thidx, nx, k2, p)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k3)
        else:
            _aug_linear_ws(tmp, u, A, Bp, Bu, Ft, thidx, nx, k3, p)
        for i in range(n):
            tmp[i] = x[i] + h * k3[i]
        if kind == 1:
            _aug_soft(tmp, u[0], q, Ft, thidx, nx, k4)
        else:
            _aug_linear_ws(tmp, u, A, Bp, Bu, Ft, thidx, nx, k4, p)
        c = h / 6.0
        for i in range(n):
            x[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


#: the soft model's right-hand side on scalars (one definition, in ``actuator_jit``)
_soft_rhs = aj.soft_rhs


@njit(cache=True, nogil=True)
def _integrate_soft(z, u0, dt, nsteps, rk4, q, Ft, thidx, nx):
    """``_integrate`` for the soft model (kind 1) in place on z, every stage in scalars
    (the same arithmetic as the array version: x + (0.5·h)·k, x + (h/6)·(k1 + 2k2 + 2k3 + k4))."""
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
def _aug_linear_ws(z, u, A, Bp, Bu, Ft, thidx, nx, out, p):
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
def _soft_disc_ws(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, Phi, Qd, W):
    """(Φ, Qd) of the soft model at z into Phi, Qd (``_soft_disc`` without Van Loan)."""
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
    expm_ws(G, E, W[o:], nx)       # rows ≥ nx: Fθ·Δt on the diagonal, then zeros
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


@njit(cache=True, nogil=True)
def _step_ws(kind, z, P, u, y, dt, predict, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx,
             Qc, s2, van_loan, Phi_c, Qd_c, H, R, W, zo, so, ro, So):
    """One predict (when ``predict``) + Joseph update in place on z, P; writes σ into so, the
    innovation into ro, S into So; returns (NIS, finite) where finite says z⁺, P⁺ and NIS
    are all finite."""
    n = z.shape[0]
    ny = y.shape[0]
    o = 0
    Phi, o = _take(W, o, n, n)
    Qd, o = _take(W, o, n, n)
    T, o = _take(W, o, n, n)
    M, o = _take(W, o, n, n)
    vec, o = _take(W, o, 6, n)
    PHt, o = _take(W, o, n, ny)
    K, o = _take(W, o, n, ny)
    Kt, o = _take(W, o, ny, n)
    Xs, o = _take(W, o, ny, n)
    LU, o = _take(W, o, ny, ny)
    KR, o = _take(W, o, n, ny)
    wv, o = _take(W, o, ny, 1)
    rv, o = _take(W, o, ny, 1)
    Wr = W[o:]
    if predict:
        if kind == 1:
            if van_loan:
                Ph, Qq = _soft_disc(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, van_loan)
                for i in range(n):
                    for j in range(n):
                        Phi[i, j] = Ph[i, j]
                        Qd[i, j] = Qq[i, j]
            else:
                _soft_disc_ws(z, dt, q, Ft, thidx, nx, Qc, Bu, s2, Phi, Qd, Wr)
        else:
            for i in range(n):
                for j in range(n):
                    Phi[i, j] = Phi_c[i, j]
                    Qd[i, j] = Qd_c[i, j]
        if kind == 1:
            _integrate_soft(z, u[0], dt, nsteps, rk4, q, Ft, thidx, nx)
        else:
            _integrate_ws(kind, z, u, dt, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx,
                          vec[0], vec[1], vec[2], vec[3], vec[4], vec[5])
        # P⁻ = 0.5 (M + Mᵀ), M = Φ P Φᵀ + Qd
        _mm(Phi, P, T)
        _mm_bt(T, Phi, M)
        for i in range(n):
            for j in range(n):
                M[i, j] = M[i, j] + Qd[i, j]
        for i in range(n):
            for j in range(n):
                P[i, j] = 0.5 * (M[i, j] + M[j, i])
    # update (update_linear_h)
    for i in range(ny):
        s = 0.0
        for j in range(n):
            s += H[i, j] * z[j]
        ro[i] = y[i] - s
        rv[i, 0] = ro[i]
    _mm_bt(P, H, PHt)
    for i in range(ny):
        for j in range(ny):
            s = 0.0
            for k in range(n):
                if H[i, k] != 0.0:
                    s += H[i, k] * PHt[k, j]
            LU[i, j] = s + R[i, j]
    for i in range(ny):
        for j in range(ny):
            So[i, j] = 0.5 * (LU[i, j] + LU[j, i])
    for i in range(ny):
        for j in range(n):
            Kt[i, j] = PHt[j, i]
    # Kᵀ = S⁻¹ (P Hᵀ)ᵀ
    _lu_solve_ws(So, Kt, LU, Xs)
    for i in range(n):
        for j in range(ny):
            K[i, j] = Xs[j, i]
    for i in range(n):
        s = 0.0
        for j in range(ny):
            s += K[i, j] * ro[j]
        z[i] += s
    # IKH = I − K H  (into Phi: no longer needed)
    IKH = Phi
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(ny):
                if K[i, k] != 0.0:
                    s += K[i, k] * H[k, j]
            IKH[i, j] = (1.0 if i == j else 0.0) - s
    _mm(IKH, P, T)
    _mm_bt(T, IKH, M)
    _mm(K, R, KR)
    _mm_bt(KR, K, Qd)       # Qd no longer needed: holds K R Kᵀ
    finite = True
    for i in range(n):
        for j in range(n):
            M[i, j] = M[i, j] + Qd[i, j]
    for i in range(n):
        for j in range(n):
            v = 0.5 * (M[i, j] + M[j, i])
            P[i, j] = v
            if not math.isfinite(v):
                finite = False
    _lu_solve_ws(So, rv, LU, wv)
    nis = 0.0
    for i in range(ny):
        nis += ro[i] * wv[i, 0]
    if not math.isfinite(nis):
        finite = False
    for i in range(n):
        zo[i] = z[i]
        if not math.isfinite(z[i]):
            finite = False
        so[i] = math.sqrt(max(P[i, i], 0.0))
    return nis, finite


#: length of the packed soft-model parameter block (``actuator_jit.SOFT_PARAMS`` + derived:
#: ``exp(imax/aw_di)`` and the reciprocals of ``actuator_jit.RECIPROCALS``), a constant of the
#: compiled kernels (cached with them: see ``_jit_guard`` at the end of this module)
_NQ = aj.NQ
#: header of the packed constants: model kind (1 soft, 0 linear), RK4 (1/0), Van Loan (1/0),
#: nx, s2 (the scalars ``step_packed`` would otherwise take as arguments)
_HDR = 5


@njit(cache=True, nogil=True)
def _unpack(C, n, nx, nu, ny):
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
    Phi_c, o = _take(C, o, n, n)
    Qd_c, o = _take(C, o, n, n)
    return q, A, Bp, Bu, Ft, Qc, H, R, Phi_c, Qd_c


@njit(cache=True, nogil=True)
def _load_compensation(q, z, thidx, nx):
    """``ParameterEKF._update_load_compensation`` on the packed constants: with α = q[ELLA] > 0,
    ``v = max(0, −f̂_a)``; ℓ = q[ELL] drops to v at once and rises towards it by α per
    sample."""
    a = q[aj.ELLA]
    if not a > 0.0:
        return
    fa = 0.0
    for j in range(thidx.shape[0]):
        if thidx[j] == 0:
            fa = z[nx + j]
    v = -fa
    if not v > 0.0:
        v = 0.0
    ell = q[aj.ELL]
    q[aj.ELL] = v if v <= ell else ell + a * (v - ell)


@njit(cache=True, nogil=True)
def step_packed(z, P, u, un, y, dt, predict, nsteps, thidx, C, W, out):
    """``_step_ws`` with the constants and the scalar settings packed in C (``FastPath._pack``;
    header ``_HDR``) and the outputs packed in ``out = [z⁺ (n), σ (n), r (ny), S (ny²), NIS,
    flag]``; z, P updated in place; u is the command held over the prediction, ``un`` the new
    one (stored by the caller for the next step). Returns the NIS when z⁺, P⁺ and NIS are all
    finite (flag 1), else NaN: flag 0 (a result not finite), or flag −1 when y or ``un`` is
    not finite, checked first (then nothing is touched: the caller raises the plain path's
    error)."""
    n = z.shape[0]
    ny = y.shape[0]
    nu = u.shape[0]
    k = 2 * n + ny + ny * ny
    for i in range(ny):
        if not math.isfinite(y[i]):
            out[k + 1] = -1.0
            return math.nan
    for i in range(un.shape[0]):
        if not math.isfinite(un[i]):
            out[k + 1] = -1.0
            return math.nan
    kind = int(C[0])
    rk4 = C[1] != 0.0
    van_loan = C[2] != 0.0
    nx = int(C[3])
    s2 = C[4]
    q, A, Bp, Bu, Ft, Qc, H, R, Phi_c, Qd_c = _unpack(C, n, nx, nu, ny)
    zo = out[0:n]
    so = out[n:2 * n]
    ro = out[2 * n:2 * n + ny]
    So = out[2 * n + ny:k].reshape((ny, ny))
    nis, fin = _step_ws(kind, z, P, u, y, dt, predict, nsteps, rk4, q, A, Bp, Bu, Ft, thidx, nx,
                        Qc, s2, van_loan, Phi_c, Qd_c, H, R, W, zo, so, ro, So)
    out[k] = nis
    out[k + 1] = 1.0 if fin else 0.0
    if fin and kind == 1:
        _load_compensation(q, z, thidx, nx)
    return nis if fin else math.nan


@njit(cache=True, nogil=True)
def run_stream(kind, t, Y, U, z, P, Ts, substeps, rk4, van_loan, nx, s2, thidx, C, W,
               PhiS, QdS, didx, Z, SIG, NIS, INN):
    """The whole stream through ``_step_ws`` in one compiled loop, from a freshly reset
    filter (z, P updated in place): sample 0 is an update only, sample k predicts over
    t[k] − t[k−1] with U[k−1] (Φ, Qd of the linear model from PhiS/QdS[didx[k]]). Fills Z,
    SIG, NIS, INN row by row; returns the number of samples done (< K at the first sample
    whose result is not finite: the caller falls back to the checked per-step path)."""
    K = t.shape[0]
    n = z.shape[0]
    ny = Y.shape[1]
    q, A, Bp, Bu, Ft, Qc, H, R, Phi_c, Qd_c = _unpack(C, n, nx, U.shape[1], ny)
    S = np.empty((ny, ny))
    q[aj.ELL] = 0.0
    for k in range(K):
        predict = k > 0
        dt = 1.0
        nsteps = 1
        if predict:
            dt = t[k] - t[k - 1]
            nsteps = max(1, int(math.ceil(substeps * dt / Ts - 1e-9)))
            if kind == 0:
                Phi_c = PhiS[didx[k]]
                Qd_c = QdS[didx[k]]
        uk = U[k - 1] if predict else U[0]
        nis, fin = _step_ws(kind, z, P, uk, Y[k], dt, predict, nsteps, rk4, q, A, Bp, Bu, Ft,
                            thidx, nx, Qc, s2, van_loan, Phi_c, Qd_c, H, R, W, Z[k], SIG[k],
                            INN[k], S)
        NIS[k] = nis
        if not fin:
            return k
        if kind == 1:
            _load_compensation(q, z, thidx, nx)
    return K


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
            self.q[aj.ELLA] = float(c.load_compensation)
            self.A = self.Bp = self._dummy
        Cx, Cp = m.h_jacobians(x0, p0)
        self.H = np.ascontiguousarray(np.hstack([Cx, Cp[:, ekf.theta_idx]]), float)
        self.R = np.ascontiguousarray(c.R, float)
        self._bounded = c.theta_min is not None and (
            np.any(np.isfinite(c.theta_min)) or np.any(np.isfinite(np.asarray(c.theta_max))))
        self._pack()

    def _pack(self) -> None:
        """Constants in one float array C (the layout ``_unpack`` reads), a workspace W and
        the packed output buffer: the per-step call passes few arrays and allocates none."""
        ekf = self.ekf
        n, nx, nu, ny = ekf.n, self.nx, self.Bu.shape[1], self.H.shape[0]
        A = self.A if self.kind == "linear" else np.zeros((nx, nx))
        Bp = self.Bp if self.kind == "linear" else np.zeros((nx, 3))
        q = np.zeros(_NQ)
        q[: self.q.size] = self.q
        hdr = np.array([1.0 if self.kind == "soft" else 0.0, 1.0 if self.rk4 else 0.0,
                        1.0 if self.van_loan else 0.0, float(nx), self.s2])
        assert hdr.size == _HDR
        parts = [hdr, q, A, Bp, self.Bu, self.Ft, self.Qc, self.H, self.R, np.zeros((n, n)),
                 np.zeros((n, n))]
        self.C = np.ascontiguousarray(np.concatenate([np.ravel(np.asarray(x, float)) for x in parts]))
        self._ell = _HDR + aj.ELL              # ℓ in C: synchronised with ekf.ell around each call
        self._phi_off = self.C.size - 2 * n * n
        self._phi_key = None
        self.W = np.zeros(64 * (n + nu) ** 2 + 64)
        self.out = np.zeros(2 * n + ny + ny * ny + 2)
        self._n, self._ny, self._nu = n, ny, nu
        self._yshape, self._ushape = (ny,), (nu,)
        # the packed output's parts: z⁺ [0, n), σ [n, 2n), r [2n, i_S), S [i_S, i_nis)
        self._i_r, self._i_S, self._i_nis = 2 * n, 2 * n + ny, 2 * n + ny + ny * ny
        self._S_shape = (ny, ny)
        self._kcode = 1 if self.kind == "soft" else 0
        self._last_dt = None
        self._last_ns = 1
        self._ns_of: dict = {}                    # dt -> sub-steps (the plain rule, _nsteps)
        self._linear = self.kind == "linear"
        # PackedStepResult's lazy fields (sigma, innovation, S): (slice, shape) of the output
        self._lay = ((slice(n, 2 * n), None), (slice(2 * n, self._i_S), None),
                     (slice(self._i_S, self._i_nis), self._S_shape))
        c = ekf.config
        self._max_gap = c.max_gap if c.max_gap > 0 else math.inf
        self._guard_on = c.guard_nis > 0
        global _ekf
        from . import ekf as _ekf_mod
        _ekf = _ekf_mod
        self._warm()

    def _warm(self) -> None:
        """Load the compiled per-step kernel now (numba's cache load takes ~0.5 s on first
        use in a process) with one step on scratch data, so that the first real sample is not
        delayed by it (a node would otherwise queue ~50 samples at 100 Hz behind it)."""
        n, nu, ny = self._n, self._nu, self._ny
        step_packed(np.zeros(n), np.eye(n), np.zeros(nu), np.zeros(nu), np.zeros(ny),
                    float(self.ekf.T), True, 1, self.thidx, self.C, self.W, self.out)
        self.C[self._ell] = 0.0

    def _set_linear_disc(self, dt: float) -> None:
        key = round(float(dt), 12)
        if key != self._phi_key:
            Phi, Qd = self._linear_disc(dt)
            n2 = self._n * self._n
            o = self._phi_off
            self.C[o:o + n2] = Phi.ravel()
            self.C[o + n2:o + 2 * n2] = Qd.ravel()
            self._phi_key = key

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
            self.q[aj.ELL] = ekf.ell
            ekf.z, ekf.P = predict_soft(ekf.z, ekf.P, u, dt, ns, self.rk4, self.q, self.Ft,
                                        self.thidx, self.nx, self.Qc, self.Bu, self.s2,
                                        self.van_loan)
        else:
            Phi, Qd = self._linear_disc(dt)
            ekf.z, ekf.P = predict_linear(ekf.z, ekf.P, u, dt, ns, self.rk4, self.A, self.Bp,
                                          self.Bu, self.Ft, self.thidx, self.nx, Phi, Qd)

    def step(self, t, y, u):
        """``ParameterEKF.step`` for the usual sample in few Python operations: a filter
        already started, ``t`` a Python float with ``0 < t − t_prev ≤ max_gap`` (finite),
        y and u float64 vectors of the model's sizes. Anything else goes to
        :meth:`_step_checked` (the complete checks, the plain path's errors in its order),
        and so do a refused or non-finite result and the NIS guard (:meth:`_step_tail`).
        The result is a :class:`~fdi_ros.estimation.ekf.PackedStepResult` (σ, innovation and
        S cut from the step's copy of the output buffer when first read)."""
        ekf = self.ekf
        tp = ekf.t
        if (tp is None or type(t) is not float or type(y) is not _ND or type(u) is not _ND
                or y.dtype is not _F8 or u.dtype is not _F8 or y.shape != self._yshape
                or u.shape != self._ushape or self._bounded):
            return self._step_checked(t, y, u)
        dt = t - tp
        if not (0.0 < dt < math.inf and dt <= self._max_gap):
            return self._step_checked(t, y, u)
        if dt == self._last_dt:
            ns = self._last_ns
        else:
            ns = self._ns_of.get(dt)
            if ns is None or self._linear:
                ns = self._new_dt(dt)
            else:
                self._last_dt = dt
                self._last_ns = ns
        C = self.C
        C[self._ell] = ekf.ell
        nis = step_packed(ekf.z, ekf.P, ekf.u, u, y, dt, True, ns, self.thidx, C, self.W,
                          self.out)
        ekf.ell = C[self._ell]
        if nis != nis or self._guard_on:          # not finite, input refused, or a guard
            return self._step_tail(t, y, u, False)
        o = self.out.copy()
        ekf.t = t
        ekf.u = u
        ekf.steps += 1
        r = _new(_ekf.PackedStepResult)
        r.t = t
        r.z = o[:self._n]
        r.nis = nis
        r.names = ekf.names
        r.output_names = ekf.output_names
        r._o = o
        r._lay = self._lay
        return r

    def _new_dt(self, dt: float) -> int:
        """The sub-steps for a new time step (cached per dt) and, for the linear model, its
        (Φ, Qd) in the packed constants."""
        ns = self._ns_of.get(dt)
        if ns is None:
            if len(self._ns_of) > 256:
                self._ns_of.clear()
            ns = self._ns_of[dt] = self._nsteps(dt)
        if self._linear:
            self._set_linear_disc(dt)
        self._last_dt = dt
        self._last_ns = ns
        return ns

    def _step_checked(self, t, y, u):
        """:meth:`step` for any input (the first sample, a time stamp that is not a Python
        float, an input that is not a float64 vector of the right size, a time step not in
        (0, max_gap]). ``ParameterEKF.step`` in one compiled call, or None when the plain step must run
        (bounds on θ). Same checks and errors (they are delegated to ``ParameterEKF._check``
        / ``_check_gap`` whenever an input looks wrong, in the plain order: gap, measurement,
        command, time), same guard (``ParameterEKF._guard``), same overflow handling
        (``FilterOverflow`` after a reset), same result. z and P are updated in place; the
        result's arrays are views of one fresh copy of the output buffer. The finiteness of
        y and u is checked by the kernel before it touches anything (a NaN returned)."""
        if self._bounded:
            return None
        ekf = self.ekf
        tp = ekf.t
        if tp is None:
            dt = 1.0
        else:
            try:
                dt = t - tp
            except TypeError:
                dt = math.nan
            if not dt <= self._max_gap:
                ekf._check_gap(t)                 # TimeGap / not a number (nan passes)
        if (type(y) is not np.ndarray or type(u) is not np.ndarray or y.shape != self._yshape
                or u.shape != self._ushape or y.dtype != _F8 or u.dtype != _F8):
            y = ekf._check("measurement", y, self._ny)   # raises RejectedSample when wrong
            u = ekf._check("command", u, self._nu)
        try:
            t_ok = math.isfinite(t)
        except TypeError:
            t_ok = False
        if not (t_ok and dt > 0):
            self._refuse(t, tp, y, u)             # raises (plain order of the checks)
        if tp is None:
            ns = 1
            up = u
        else:
            dt = float(dt)
            if dt != self._last_dt:
                self._last_dt = dt
                self._last_ns = self._nsteps(dt)
                if self.kind == "linear":
                    self._set_linear_disc(dt)
            ns = self._last_ns
            up = ekf.u
        self.C[self._ell] = ekf.ell
        nis = step_packed(ekf.z, ekf.P, up, u, y, dt, tp is not None, ns, self.thidx, self.C,
                          self.W, self.out)
        ekf.ell = float(self.C[self._ell])
        tf = float(t)
        if nis != nis or self._guard_on:          # not finite, input refused, or a guard
            return self._step_tail(tf, y, u, tp is None)
        o = self.out.copy()
        ekf.t = tf
        ekf.u = u
        ekf.steps += 1
        n, i_r, i_S, i_nis = self._n, self._i_r, self._i_S, self._i_nis
        return _ekf.StepResult(tf, o[:n], o[n:i_r], o[i_r:i_S], o[i_S:i_nis].reshape(self._S_shape),
                               nis, ekf.names, ekf.output_names, tp is None, False)

    def _refuse(self, t, tp, y, u):
        """The plain path's error for a sample refused before the kernel (time not finite or
        not increasing): measurement and command are checked first, as there."""
        ekf = self.ekf
        ekf._check("measurement", y, self._ny)
        ekf._check("command", u, self._nu)
        if not math.isfinite(t):
            raise _ekf.RejectedSample(f"time stamp {t!r} is not finite")
        raise _ekf.RejectedSample(
            f"time stamp {t:.6f} s is not after the previous one ({tp:.6f} s)")

    def _step_tail(self, tf, y, u, was_reset):
        """The rest of :meth:`step` when the kernel refused the input (flag −1: the plain
        error), a result is not finite (``FilterOverflow`` unless the guard reset the
        filter), or the NIS guard is on."""
        ekf = self.ekf
        out = self.out
        n, ny = self._n, self._ny
        if out[-1] == -1.0:
            ekf._check("measurement", y, ny)      # raises: y or u is not finite
            ekf._check("command", u, self._nu)
            raise AssertionError("the kernel refused a finite sample")  # pragma: no cover
        o = out.copy()
        nis = float(o[-2])
        ekf.t = tf
        ekf.u = u
        ekf.steps += 1
        tripped = ekf._guard(nis) if self._guard_on else False
        if tripped:
            z = ekf.z.copy()
            sigma = np.sqrt(np.maximum(np.diag(ekf.P), 0.0))
        else:
            z, sigma = o[:n], o[n:2 * n]
        # ParameterEKF.step's overflow rule: NIS, z and P finite (after a guard reset)
        if not (o[-1] == 1.0 or (tripped and math.isfinite(nis) and bool(np.all(np.isfinite(ekf.z)))
                                 and bool(np.all(np.isfinite(ekf.P))))):
            ekf.reset()
            raise _ekf.FilterOverflow(_OVERFLOW_MSG)
        return _ekf.StepResult(tf, z, sigma, o[2 * n:2 * n + ny],
                               o[2 * n + ny:2 * n + ny + ny * ny].reshape(ny, ny), nis,
                               ekf.names, ekf.output_names, was_reset, tripped)

    def run_arrays(self, t, Y, U):
        """The whole stream (K,), (K, ny), (K, nu) from a freshly reset filter in one compiled
        loop (:func:`run_stream`): (Z, SIG, NIS, INN) equal to stepping sample by sample, or
        None when the checked per-step path must run instead (bounds, NIS guard, a
        non-finite or wrongly shaped input, time not increasing, a gap above ``max_gap``, a
        result that is not finite). The filter state afterwards is that of the last step."""
        ekf = self.ekf
        c = ekf.config
        m = ekf.model
        if self._bounded or c.guard_nis > 0 or ekf.t is not None:
            return None
        t = np.ascontiguousarray(t, float)
        Y = np.ascontiguousarray(Y, float)
        U = np.ascontiguousarray(U, float)
        K = t.shape[0]
        if (K == 0 or t.ndim != 1 or Y.shape != (K, m.ny) or U.shape != (K, m.nu)
                or not (np.all(np.isfinite(t)) and np.all(np.isfinite(Y)) and np.all(np.isfinite(U)))):
            return None
        d = np.diff(t)
        if d.size and (not np.all(d > 0) or (c.max_gap > 0 and d.max() > c.max_gap)):
            return None
        n = ekf.n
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
        z0, P0 = ekf.z.copy(), ekf.P.copy()
        Z = np.empty((K, n))
        SIG = np.empty((K, n))
        NIS = np.empty(K)
        INN = np.empty((K, m.ny))
        done = run_stream(1 if self.kind == "soft" else 0, t, Y, U, ekf.z, ekf.P, float(ekf.T),
                          float(c.substeps), self.rk4, self.van_loan, self.nx, self.s2,
                          self.thidx, self.C, self.W, PhiS, QdS, didx, Z, SIG, NIS, INN)
        if done < K:
            ekf.z, ekf.P = z0, P0
            self.C[self._ell] = ekf.ell
            return None
        ekf.ell = float(self.C[self._ell])
        ekf.t = float(t[-1])
        ekf.u = U[-1].copy()
        ekf.steps += K
        return Z, SIG, NIS, INN

    def update(self, y):
        """(r, S, NIS), or None when the plain update must run (bounds on θ)."""
        if self._bounded:
            return None
        ekf = self.ekf
        ekf.z, ekf.P, r, S, nis = update_linear_h(ekf.z, ekf.P, np.asarray(y, float), self.H, self.R)
        return r, S, float(nis)


_OVERFLOW_MSG = ("the sample overflows the filter (estimate or covariance not finite: absurd "
                 "measurement or command): filter re-initialised")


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


# the cached kernels above inline actuator_jit's functions: their on-disk cache is bound to
# the bytes of this file and of actuator_jit.py (an edit of either recompiles them)
_jit_guard(globals())
