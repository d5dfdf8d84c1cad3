"""One-step predictor of the soft actuator model for prediction-error identification (compiled).

The identification criterion needs, for a candidate set of physical parameters and noise
levels, the one-step prediction errors (innovations) r_k = y_k − ŷ_{k|k−1} of the soft
model over a whole recording and their covariances S_k, many hundred times per fit. This
module runs that predictor as one numba loop: a continuous–discrete EKF over
``z = [n_f, i2, n_m, n_l, s0, s_l, Q_l]`` (the soft model's six states and the unknown load
torque Q_l as a random walk, so that loads coming and going in a fault-free recording are
followed instead of biasing the plant parameters), the state integrated with RK4 sub-steps
of :func:`fdi_ros.models.actuator_jit.soft_rhs` with the recorded speed command n_ref held,
``Φ`` and the zero-order-hold input map Γ from one matrix exponential of the Jacobian
(:func:`fdi_ros.models.actuator_jit.soft_jacobians`), ``Qd = Q1·T + σ_d²·ΓΓᵀ`` (the held
speed-demand noise v_d) ``+ q_l`` on Q_l, ``R = diag(σ_n², (σ_s/α)²)`` on ``[n_m, s_m/α]``,
Joseph-form update. The same equations as the project's EKF-NL (seed eq. 2–11) with θ = [Q_l]
instead of [f_a, f_s]; it is kept here, not in ``fdi_ros.estimation``, because the fit needs
S_k and a loop without per-sample Python. :func:`simulate_outputs` is the free-run
(output-error) simulation of the same model from n_ref and a load profile, for the
simulated-versus-measured figure.
"""
from __future__ import annotations

import math

import numpy as np

from ..models.actuator_jit import available, njit, soft_jacobians, soft_param_array, soft_rhs

NZ = 7  # [n_f, i2, n_m, n_l, s0, s_l, Q_l]


@njit(cache=True, nogil=True)
def _mm(A, B, C):
    """C = A·B for small square matrices (plain loops: no BLAS call overhead)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += A[i, k] * B[k, j]
            C[i, j] = s


@njit(cache=True, nogil=True)
def _expm(M):
    """Matrix exponential: Osborne balancing ``D⁻¹MD`` (exact similarity; the states' scales
    differ by 10⁴), then scaling and squaring with a degree-10 Taylor polynomial of the
    balanced matrix scaled to ∞-norm ≤ 0.5 (truncation ≈ 1e-11 relative)."""
    n = M.shape[0]
    d = np.ones(n)
    B = M.copy()
    for _ in range(4):
        for i in range(n):
            c = 0.0
            r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(B[j, i])
                    r += abs(B[i, j])
            if c > 0.0 and r > 0.0:
                f = math.sqrt(r / c)
                d[i] *= f
                for j in range(n):
                    B[i, j] /= f
                    B[j, i] *= f
    nrm = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += abs(B[i, j])
        if s > nrm:
            nrm = s
    sq = 0
    if nrm > 0.5:
        sq = int(math.ceil(math.log2(nrm / 0.5)))
    B *= 2.0 ** (-sq)
    E = np.eye(n)
    term = np.eye(n)
    tmp = np.empty((n, n))
    for k in range(1, 11):
        _mm(term, B, tmp)
        for i in range(n):
            for j in range(n):
                term[i, j] = tmp[i, j] / k
                E[i, j] += term[i, j]
    for _ in range(sq):
        _mm(E, E, tmp)
        E[:, :] = tmp
    # undo the balancing: expm(M) = D·expm(B)·D⁻¹
    for i in range(n):
        for j in range(n):
            E[i, j] *= d[i] / d[j]
    return E


@njit(cache=True, nogil=True)
def _rk4(q, u0, ql, z, h, nsub):
    x0, x1, x2, x3, x4, x5 = z[0], z[1], z[2], z[3], z[4], z[5]
    for _ in range(nsub):
        a0, a1, a2, a3, a4, a5 = soft_rhs(q, u0, 0.0, ql, x0, x1, x2, x3, x4, x5)
        b0, b1, b2, b3, b4, b5 = soft_rhs(q, u0, 0.0, ql, x0 + 0.5 * h * a0, x1 + 0.5 * h * a1,
                                          x2 + 0.5 * h * a2, x3 + 0.5 * h * a3,
                                          x4 + 0.5 * h * a4, x5 + 0.5 * h * a5)
        c0, c1, c2, c3, c4, c5 = soft_rhs(q, u0, 0.0, ql, x0 + 0.5 * h * b0, x1 + 0.5 * h * b1,
                                          x2 + 0.5 * h * b2, x3 + 0.5 * h * b3,
                                          x4 + 0.5 * h * b4, x5 + 0.5 * h * b5)
        d0, d1, d2, d3, d4, d5 = soft_rhs(q, u0, 0.0, ql, x0 + h * c0, x1 + h * c1, x2 + h * c2,
                                          x3 + h * c3, x4 + h * c4, x5 + h * c5)
        x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 += h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 += h / 6.0 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        x4 += h / 6.0 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        x5 += h / 6.0 * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
    z[0], z[1], z[2], z[3], z[4], z[5] = x0, x1, x2, x3, x4, x5


@njit(cache=True, nogil=True)
def predict_errors(q, T, nsub, Y, U, rn, rs, sd2, q1, ql, P0, INN, S3, ZP):
    """Run the predictor over one recording: ``Y`` (K, 2) = [n_m, s_m/α], ``U`` (K,) the
    command held from each sample to the next. Fills ``INN`` (K, 2) innovations, ``S3``
    (K, 3) = (S₀₀, S₀₁, S₁₁) and ``ZP`` (K, 7) the prior estimates. Returns the number of
    samples processed (< K when the filter overflowed: the caller treats the parameters as
    infeasible)."""
    K = Y.shape[0]
    z = np.zeros(NZ)
    P = P0.copy()
    A = np.zeros((6, 6))
    Bp = np.zeros((6, 3))
    M = np.zeros((NZ + 1, NZ + 1))
    T1 = np.empty((NZ, NZ))
    h = T / nsub
    rtauf = 1.0 / q[13]
    for k in range(K):
        if k > 0:
            A[:, :] = 0.0
            Bp[:, :] = 0.0
            soft_jacobians(z, 0.0, q, A, Bp)
            M[:, :] = 0.0
            for i in range(6):
                for j in range(6):
                    M[i, j] = A[i, j] * T
                M[i, 6] = Bp[i, 2] * T
            M[0, NZ] = rtauf * T
            E = _expm(M)
            Phi = np.ascontiguousarray(E[:NZ, :NZ])
            _rk4(q, U[k - 1], z[6], z, h, nsub)
            _mm(Phi, P, T1)
            for i in range(NZ):
                for j in range(NZ):
                    P[i, j] = 0.0
                    for m in range(NZ):
                        P[i, j] += T1[i, m] * Phi[j, m]
            for i in range(NZ):
                gi = E[i, NZ]
                for j in range(NZ):
                    P[i, j] += sd2 * gi * E[j, NZ]
            for i in range(6):
                P[i, i] += q1[i] * T
            P[6, 6] += ql
        for i in range(NZ):
            ZP[k, i] = z[i]
        r0 = Y[k, 0] - z[2]
        r1 = Y[k, 1] - z[4]
        s00 = P[2, 2] + rn
        s01 = 0.5 * (P[2, 4] + P[4, 2])
        s11 = P[4, 4] + rs
        det = s00 * s11 - s01 * s01
        if not (det > 0.0) or not math.isfinite(det):
            return k
        i00 = s11 / det
        i01 = -s01 / det
        i11 = s00 / det
        INN[k, 0] = r0
        INN[k, 1] = r1
        S3[k, 0] = s00
        S3[k, 1] = s01
        S3[k, 2] = s11
        # gain K = P Hᵀ S⁻¹ (H picks n_m and s0)
        Kg = np.empty((NZ, 2))
        for i in range(NZ):
            a = P[i, 2]
            b = P[i, 4]
            Kg[i, 0] = a * i00 + b * i01
            Kg[i, 1] = a * i01 + b * i11
        for i in range(NZ):
            z[i] += Kg[i, 0] * r0 + Kg[i, 1] * r1
        IKH = np.eye(NZ)
        for i in range(NZ):
            IKH[i, 2] -= Kg[i, 0]
            IKH[i, 4] -= Kg[i, 1]
        _mm(IKH, P, T1)
        for i in range(NZ):
            for j in range(NZ):
                v = 0.0
                for m in range(NZ):
                    v += T1[i, m] * IKH[j, m]
                P[i, j] = v
        for i in range(NZ):
            for j in range(NZ):
                P[i, j] += Kg[i, 0] * rn * Kg[j, 0] + Kg[i, 1] * rs * Kg[j, 1]
        for i in range(NZ):
            for j in range(i + 1, NZ):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v
        ok = True
        for i in range(NZ):
            if not math.isfinite(z[i]):
                ok = False
        if not ok:
            return k
    return K


@njit(cache=True, nogil=True)
def simulate_outputs(q, T, nsub, U, QL, OUT):
    """Free-run simulation of the soft model from rest with the command ``U`` (K,) held over
    each sample and the load ``QL`` (K,): ``OUT`` (K, 2) = [n_m, s0] at the samples."""
    z = np.zeros(NZ)
    for k in range(U.shape[0]):
        OUT[k, 0] = z[2]
        OUT[k, 1] = z[4]
        _rk4(q, U[k], QL[k], z, T / nsub, nsub)


def packed(params) -> np.ndarray:
    """The compiled model's parameter array for :class:`ActuatorParams` ``params``
    (load compensation off)."""
    return soft_param_array(params)


__all__ = ["available", "predict_errors", "simulate_outputs", "packed", "NZ"]
