"""The NumPy backend of :class:`~fdi_ros.estimation.ekf.ParameterEKF`: seed eq. 2–11 in plain NumPy/SciPy.

The reference arithmetic, for any :class:`~fdi_ros.models.base.StateSpaceModel`:

* prediction (eq. 2–6): ``z`` integrated over Δt by RK4 or Euler sub-steps
  (:func:`~.base.n_substeps`) of ``[f(x, u, θ); Fθ·θ]`` with u held; ``F = [[∂f/∂x, ∂f/∂θ],
  [0, Fθ]]`` at the prior estimate, ``Φ = e^{FΔt}``, ``P⁻ = Φ P⁺ Φᵀ + Qd`` with ``Qd =
  blockdiag(Q1·Δt, Q2·Δt/T)`` or the Van Loan integral, plus the held speed-demand noise
  through the zero-order-hold input map Γ (``σ_d² Γ Γᵀ``) — :meth:`NumpyBackend.discretization`;
  models with an exact discretisation hook (``model.discretize(dt)``, the rotor) step x with
  it and take Φ and ∂x⁺/∂p from it (:meth:`NumpyBackend.discrete_noise` for Qd);
* update (eq. 7–11): ``r = y − h(x⁻, θ⁻)``, ``H = [Cx, Cθ]``, ``S = H P⁻ Hᵀ + R``,
  ``K = P⁻ Hᵀ S⁻¹``, ``z⁺ = z⁻ + K r``, the projection onto the θ bounds
  (:func:`project`), then the Joseph form ``P⁺ = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ``.

The compiled backends are kept equal to this one by ``test/test_fast_equivalence.py`` and
``test/test_rotor_jit.py`` (every configuration option, 1e-9).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ...models.base import Integrator, StateSpaceModel
from .base import FilterSpec, n_substeps


class AugmentedDynamics(StateSpaceModel):
    """The augmented dynamics ``[f(x, u, θ); Fθ·θ]`` seen by the integrator, with ℓ held."""

    def __init__(self, spec: FilterSpec, ell: float = 0.0):
        self._spec = spec
        self._ell = ell

    def f(self, z, u, p=None):
        s = self._spec
        x, th = z[: s.nx], z[s.nx:]
        dx = s.model.f(x, u, s.p_full(th, self._ell))
        return np.concatenate([dx, s.Ftheta * th])


def project(spec: FilterSpec, z: np.ndarray, P: np.ndarray):
    """Estimate projection onto the θ bounds, weighted by P⁻¹ (Simon & Chia 2002):
    ``z ← z − P eᵢ (zᵢ − bᵢ)/Pᵢᵢ`` for each violated bound, so correlated components
    (e.g. f_a beside a load held at Q_l ≥ 0) take up what the bound removes; the active
    bound is then a perfect measurement, ``P ← P − P eᵢ eᵢᵀ P / Pᵢᵢ``. Returns (z, P)."""
    c = spec.config
    for j in range(spec.nt):
        i = spec.nx + j
        v = z[i]
        b = c.theta_min[j] if v < c.theta_min[j] else (c.theta_max[j] if v > c.theta_max[j] else None)
        if b is None or not P[i, i] > 0:
            continue
        Pi = P[:, i].copy()
        z = z - Pi * ((v - b) / Pi[i])
        z[i] = b
        # the active bound acts as a perfect measurement θ_j = b_j
        P = P - np.outer(Pi, Pi) / Pi[i]
        P = 0.5 * (P + P.T)
    return z, P


class NumpyBackend:
    """Seed eq. 2–11 in NumPy for one :class:`FilterSpec` (see the module doc)."""

    name = "numpy"
    step = None
    run = None

    def __init__(self, spec: FilterSpec):
        self.spec = spec
        self._qd_cache: dict = {}

    # ---------------------------------------------------------------- discretisation
    def discretization(self, z: np.ndarray, u: np.ndarray, dt: float, ell: float = 0.0):
        """(Φ, Qd) of the augmented model linearised at ``z`` over ``dt`` (eq. 4–6):
        ``F = [[∂f/∂x, ∂f/∂θ], [0, Fθ]]``, ``Φ = e^{FΔt}``, Qd by the configured scheme plus
        the held input noise through Γ."""
        s = self.spec
        c = s.config
        m = s.model
        x, th = z[: s.nx], z[s.nx:]
        p = s.p_full(th, ell)
        A, Bp, Bu = m.jacobians(x, u, p)
        n, nx = s.n, s.nx
        F = np.zeros((n, n))
        F[:nx, :nx] = A
        F[:nx, nx:] = Bp[:, s.theta_idx]
        F[nx:, nx:] = np.diag(s.Ftheta)
        Qc = np.zeros((n, n))
        Qc[:nx, :nx] = c.Q1
        # Q2 is a per-sample covariance: intensity Q2/T, contributes Q2·dt/T over dt
        Qc[nx:, nx:] = c.Q2 / s.T
        nu = Bu.shape[1]
        if c.q_discretization == "van_loan" or c.input_noise_std > 0:
            # one exponential gives Φ, the ZOH input map Γ and (Van Loan) the exact Qd
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n] = -F
            M[:n, n:] = Qc
            M[n:, n:] = F.T
            E1 = expm(M * dt)
            Phi = E1[n:2 * n, n:2 * n].T
            if c.q_discretization == "van_loan":
                Qd = Phi @ E1[:n, n:2 * n]
            else:
                Qd = Qc * dt
            if c.input_noise_std > 0:
                G = np.zeros((n + nu, n + nu))
                G[:n, :n] = F
                G[:n, n:] = np.vstack([Bu, np.zeros((s.nt, nu))])
                Gamma = expm(G * dt)[:n, n:]
                Qd = Qd + (c.input_noise_std ** 2) * (Gamma @ Gamma.T)
        else:
            Phi = expm(F * dt)
            Qd = Qc * dt
        return Phi, Qd

    def discrete_noise(self, z: np.ndarray, u: np.ndarray, dt: float, cache: bool = True,
                       ell: float = 0.0) -> np.ndarray:
        """Qd for the discrete-model path (and the UKF): ``Q1·dt`` (euler) or the Van Loan
        integral of Q1 over the state block (van_loan, linearised at ``z``; over at most one
        sample time, chained as Q ← ΦQΦᵀ + Q_h over a longer interval), and ``Q2·dt/T`` for
        θ; cached per dt when ``cache`` (LTI models)."""
        s = self.spec
        c = s.config
        key = round(float(dt), 9)
        store = self._qd_cache
        if cache and key in store:
            return store[key]
        n, nx = s.n, s.nx
        Qd = np.zeros((n, n))
        if c.q_discretization == "van_loan":
            x, th = z[:nx], z[nx:]
            A = s.model.jacobians(x, u, s.p_full(th, ell))[0]
            Mv = np.zeros((2 * nx, 2 * nx))
            Mv[:nx, :nx] = -A
            Mv[:nx, nx:] = c.Q1
            Mv[nx:, nx:] = A.T
            # Van Loan over at most one sample time, chained over longer intervals (a gap of
            # lost samples): e^{−A·dt} of a stiff, damped model (the rotor) overflows the
            # cancellation for dt ≳ 16 samples and Qd came out indefinite (eigenvalues
            # −2.5e-3 at 22 samples, 11 ms). One sample: unchanged.
            k = max(1, int(math.ceil(dt / s.T - 1e-9)))
            E1 = expm(Mv * (dt / k))
            Ph = E1[nx:, nx:].T
            Qh = Ph @ E1[:nx, nx:]
            Qh = 0.5 * (Qh + Qh.T)
            Qx = Qh
            for _ in range(k - 1):
                Qx = Ph @ Qx @ Ph.T + Qh
            Qd[:nx, :nx] = 0.5 * (Qx + Qx.T)
        else:
            Qd[:nx, :nx] = c.Q1 * dt
        Qd[nx:, nx:] = c.Q2 * dt / s.T
        if cache:
            if len(store) > 16:
                store.clear()
            store[key] = Qd
        return Qd

    # ---------------------------------------------------------------- predict / update
    def predict(self, z, P, u, dt, ell=0.0):
        """(z⁻, P⁻) after ``dt`` with the input ``u`` held (eq. 2, 4–6)."""
        s = self.spec
        m = s.model
        if hasattr(m, "discretize"):
            return self._predict_discrete(z, P, u, dt, ell)
        c = s.config
        Phi, Qd = self.discretization(z, u, dt, ell)
        integ = Integrator(c.integrator, n_substeps(c.substeps, dt, s.T))
        z = integ(AugmentedDynamics(s, ell), z, np.asarray(u, float), None, dt)
        P = Phi @ P @ Phi.T + Qd
        return z, 0.5 * (P + P.T)

    def _predict_discrete(self, z, P, u, dt, ell):
        """Prediction for models with an exact discretisation hook (the rotor): the model's
        ``discretize(dt)`` returns an object with ``step(x, u, p)`` (x at t+dt) and
        ``jacobians(x, u, p) -> (Φ, ∂x⁺/∂p, ∂x⁺/∂u)``. No integrator, no per-step exponential;
        Qd from :meth:`discrete_noise` (cached per dt; the x–θ coupling of the noise within
        one step is neglected)."""
        s = self.spec
        x, th = z[: s.nx], z[s.nx:]
        p = s.p_full(th, ell)
        d = s.model.discretize(dt)
        Ad, Bpd, _ = d.jacobians(x, u, p)
        n, nx = s.n, s.nx
        eth = np.exp(s.Ftheta * dt)
        Phi = np.zeros((n, n))
        Phi[:nx, :nx] = Ad
        Phi[:nx, nx:] = Bpd[:, s.theta_idx]
        Phi[nx:, nx:] = np.diag(eth)
        Qd = self.discrete_noise(z, u, dt, ell=ell)
        z = np.concatenate([d.step(x, u, p), eth * th])
        P = Phi @ P @ Phi.T + Qd
        return z, 0.5 * (P + P.T)

    def update(self, z, P, y, ell=0.0):
        """Measurement update with the Joseph form (eq. 7–11): (z⁺, P⁺, r, S, NIS)."""
        s = self.spec
        c = s.config
        x, th = z[: s.nx], z[s.nx:]
        p = s.p_full(th, ell)
        Cx, Cp = s.model.h_jacobians(x, p)
        H = np.hstack([Cx, Cp[:, s.theta_idx]])
        r = y - s.model.h(x, p)
        PHt = P @ H.T
        S = H @ PHt + c.R
        S = 0.5 * (S + S.T)
        K = np.linalg.solve(S, PHt.T).T
        z = z + K @ r
        if c.theta_min is not None:
            z, P = project(s, z, P)
        IKH = np.eye(s.n) - K @ H
        P = IKH @ P @ IKH.T + K @ c.R @ K.T
        P = 0.5 * (P + P.T)
        nis = float(r @ np.linalg.solve(S, r))
        return z, P, r, S, nis
