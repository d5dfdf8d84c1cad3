"""Compiled (numba) linear algebra and the EKF measurement update shared by the compiled backends.

Dense products on preallocated buffers (:func:`_mm`, :func:`_mm_bt`, and the block forms
:func:`_mm_blk` / :func:`_lu_solve_blk` for matrices whose last rows hold at most their
diagonal entry, as the augmented ``[[F, B_u], [0, 0]]·Δt``), LU solves, the matrix
exponential :func:`expm_ws` (Al-Mohy & Higham 2009 scaling and squaring with Padé orders
3–13, the algorithm of scipy's ``expm``), the sub-step rule :data:`n_substeps` (the source
of :func:`..base.n_substeps`, compiled) and :func:`joseph_update`: the residual, the gain
and the Joseph-form covariance update of seed eq. 7–11 with the θ-bound projection, the one
compiled update of the actuator and rotor backends. Every temporary comes from a flat
workspace ``W``: no allocation per step. Products skip the zero entries of one factor (the
augmented matrices are block-triangular, H selects states), which changes no result: each
entry sums the same nonzero terms in the same order.
"""
from __future__ import annotations

import math

import numpy as np

# numba is optional (extra "fast"): the import shim lives once, in models.actuator_jit
from ...models.actuator_jit import HAVE_NUMBA, njit
from ..jit_cache import guard as _jit_guard
from . import base


def available() -> bool:
    """True when numba is installed (the compiled backends can be built)."""
    return HAVE_NUMBA


#: the sub-step rule (:func:`..base.n_substeps`), the same source compiled
n_substeps = njit(nogil=True)(base.n_substeps)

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
def _lu_solve_ws(A, B, LU, X):
    """X = A⁻¹ B by LU with partial pivoting, into buffers: the block solver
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
    """Al-Mohy–Higham ℓ of ``A·scale`` (1-norm nrmA): the extra squarings the Padé order m
    needs for backward-error safety; work vectors v, w."""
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
    """R = e^A (Al-Mohy & Higham 2009 scaling and squaring, scipy's ``expm``) with every temporary in the flat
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
def _mm_bt(A, B, C):
    """C = A @ Bᵀ (C preallocated, not aliasing A or B), skipping the zero entries of B:
    each entry sums ``A[i, k]·B[j, k]`` over k ascending (the nonzero terms of the dense
    product in its order, so its value)."""
    n, m = A.shape
    p = B.shape[0]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
    for j in range(p):
        for k in range(m):
            b = B[j, k]
            if b != 0.0:
                for i in range(n):
                    C[i, j] += A[i, k] * b


def joseph_ws_size(n: int, ny: int) -> int:
    """Floats of workspace :func:`joseph_update` takes."""
    return 4 * n * n + 5 * n * ny + ny * ny + 2 * ny + n


@njit(cache=True, nogil=True)
def joseph_update(z, P, y, H, R, tmin, tmax, bounded, nx, W, ro, So):
    """The measurement update of seed eq. 7–11 for a measurement linear in z (``h = H z``;
    the actuator models, and the rotor's selection of states), in place on z and P:
    ``r = y − H z`` into ro, ``S = ½(H P Hᵀ + R + (…)ᵀ)`` into So, ``K = P Hᵀ S⁻¹`` (LU),
    ``z ← z + K r``, the projection onto the θ bounds ``[tmin, tmax]`` when ``bounded``
    (Simon & Chia 2002, as :func:`..numpy_backend.project`), then the Joseph form
    ``P ← ½(M + Mᵀ)``, ``M = (I − KH) P (I − KH)ᵀ + K R Kᵀ``. Returns (NIS, finite): NIS
    ``rᵀ S⁻¹ r`` and whether z, P and NIS are all finite. W: :func:`joseph_ws_size` floats."""
    n = z.shape[0]
    ny = y.shape[0]
    o = 0
    PHt, o = _take(W, o, n, ny)
    K, o = _take(W, o, n, ny)
    Kt, o = _take(W, o, ny, n)
    Xs, o = _take(W, o, ny, n)
    LU, o = _take(W, o, ny, ny)
    KR, o = _take(W, o, n, ny)
    wv, o = _take(W, o, ny, 1)
    rv, o = _take(W, o, ny, 1)
    IKH, o = _take(W, o, n, n)
    T, o = _take(W, o, n, n)
    M, o = _take(W, o, n, n)
    KRK, o = _take(W, o, n, n)
    Pi = W[o:o + n]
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
    if bounded:
        for j in range(n - nx):
            i = nx + j
            v = z[i]
            if v < tmin[j]:
                b = tmin[j]
            elif v > tmax[j]:
                b = tmax[j]
            else:
                continue
            if not P[i, i] > 0:
                continue
            for k in range(n):
                Pi[k] = P[k, i]
            f = (v - b) / Pi[i]
            for k in range(n):
                z[k] = z[k] - Pi[k] * f
            z[i] = b
            # the active bound acts as a perfect measurement θ_j = b_j
            d = Pi[i]
            for a in range(n):
                for c in range(n):
                    P[a, c] = P[a, c] - (Pi[a] * Pi[c]) / d
            for a in range(n):
                for c in range(a + 1, n):
                    v2 = 0.5 * (P[a, c] + P[c, a])
                    P[a, c] = v2
                    P[c, a] = v2
    # Joseph form: IKH = I − K H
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
    _mm_bt(KR, K, KRK)
    finite = True
    for i in range(n):
        for j in range(n):
            M[i, j] = M[i, j] + KRK[i, j]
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
        if not math.isfinite(z[i]):
            finite = False
    return nis, finite


# the cached kernels above inline one another only; bound to this file's bytes and base.py's
_jit_guard(globals())
