"""Unscented Kalman filter (scaled sigma points, Van der Merwe) behind the EKF's interface.

:class:`UnscentedEstimator` is a :class:`~fdi_ros.estimation.ekf.ParameterEKF` with the
prediction and the measurement update replaced by the unscented transform (Wan & van der
Merwe 2000): the augmented state ``z = [x; θ]`` is represented by 2n+1 sigma points
``z̄ ± √((n+λ)P)`` with ``λ = α²(n+κ) − n``, weights ``W_m0 = λ/(n+λ)``,
``W_c0 = W_m0 + 1 − α² + β``, ``W_i = 1/(2(n+λ))``. Each point is propagated through the
model's own exact discrete step when it has one (``model.discretize(dt)``, the rotor) and
through RK4 sub-steps of ``f`` otherwise; the process noise is additive with the same
``Qd`` as the EKF (``Q1·Δt`` or Van Loan, ``Q2·Δt/T``). The update redraws the points from
the predicted (z̄⁻, P⁻), maps them through ``h`` and forms ``S``, ``P_zy``, ``K = P_zy S⁻¹``,
``P⁺ = P⁻ − K S Kᵀ``. Configuration, ``reset()``, ``step(t, y, u)`` and the returned
:class:`~fdi_ros.estimation.ekf.StepResult` (estimate, σ, innovation, S, NIS) are the EKF's.
For a linear model the UKF equals the Kalman filter exactly (tested). The transform is a
backend of :class:`ParameterEKF` (:class:`UnscentedBackend`, the protocol of
:mod:`fdi_ros.estimation.backends.base`); checks, time handling and results are the EKF's.
"""
from __future__ import annotations

import numpy as np

from ..models.base import Integrator
from .backends.base import FilterSpec, n_substeps
from .backends.numpy_backend import AugmentedDynamics, NumpyBackend
from .ekf import ParameterEKF


class UnscentedBackend:
    """The unscented prediction and update (see the module doc) for one :class:`FilterSpec`."""

    name = "ukf"
    step = None
    run = None

    def __init__(self, spec: FilterSpec, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
        self.spec = spec
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)
        n = spec.n
        lam = self.alpha ** 2 * (n + self.kappa) - n
        if not n + lam > 0:
            raise ValueError(f"UKF scaling gives n+λ = {n + lam:.3g} <= 0; raise alpha or kappa")
        self.lam = lam
        self.Wm = np.full(2 * n + 1, 0.5 / (n + lam))
        self.Wc = self.Wm.copy()
        self.Wm[0] = lam / (n + lam)
        self.Wc[0] = self.Wm[0] + 1.0 - self.alpha ** 2 + self.beta
        self._numpy = NumpyBackend(spec)       # Qd, the EKF's

    # ---------------------------------------------------------------- sigma points
    def _sqrt(self, P):
        S = (self.spec.n + self.lam) * 0.5 * (P + P.T)
        try:
            return np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(S)
            return V * np.sqrt(np.maximum(w, 0.0))

    def sigma_points(self, z, P):
        L = self._sqrt(P)
        return np.vstack([z, z + L.T, z - L.T])          # (2n+1, n)

    def _moments(self, X):
        m = self.Wm @ X
        D = X - m
        return m, (D * self.Wc[:, None]).T @ D, D

    # ---------------------------------------------------------------- steps
    def _propagate(self, Z, u, dt, ell):
        s = self.spec
        nx = s.nx
        X, TH = Z[:, :nx], Z[:, nx:]
        P = np.zeros((Z.shape[0], s.model.np_))
        P[:, s.theta_idx] = TH
        if hasattr(s.model, "discretize"):
            Xn = s.model.discretize(dt).step(X, u, P)
            return np.hstack([Xn, np.exp(s.Ftheta * dt) * TH])
        c = s.config
        integ = Integrator(c.integrator, n_substeps(c.substeps, dt, s.T))
        aug = AugmentedDynamics(s, ell)
        return np.stack([integ(aug, z, u, None, dt) for z in Z])

    def predict(self, z, P, u, dt, ell=0.0):
        u = np.asarray(u, float)
        Z = self.sigma_points(z, P)
        Zp = self._propagate(Z, u, dt, ell)
        m, Pp, _ = self._moments(Zp)
        # LTI model with an exact hook: Qd cached per dt
        Pp = Pp + self._numpy.discrete_noise(z, u, dt, cache=hasattr(self.spec.model, "discretize"),
                                             ell=ell)
        return m, 0.5 * (Pp + Pp.T)

    def update(self, z, P, y, ell=0.0):
        s = self.spec
        c = s.config
        nx = s.nx
        Z = self.sigma_points(z, P)
        Pp = np.zeros((Z.shape[0], s.model.np_))
        Pp[:, s.theta_idx] = Z[:, nx:]
        Y = s.model.h(Z[:, :nx], Pp)
        yhat = self.Wm @ Y
        DY = Y - yhat
        DZ = Z - self.Wm @ Z
        S = (DY * self.Wc[:, None]).T @ DY + c.R
        S = 0.5 * (S + S.T)
        Pzy = (DZ * self.Wc[:, None]).T @ DY
        K = np.linalg.solve(S, Pzy.T).T
        r = np.asarray(y, float) - yhat
        z = z + K @ r
        P = P - K @ S @ K.T
        P = 0.5 * (P + P.T)
        nis = float(r @ np.linalg.solve(S, r))
        return z, P, r, S, nis


class UnscentedEstimator(ParameterEKF):
    """UKF with the :class:`ParameterEKF` configuration and interface (``config.backend`` is
    not used: the transform is its own backend)."""

    def __init__(self, config, model=None, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
        super().__init__(config, model, backend=lambda spec: UnscentedBackend(spec, alpha, beta, kappa))
        b = self.backend
        self.alpha, self.beta, self.kappa, self.lam, self.Wm, self.Wc = (
            b.alpha, b.beta, b.kappa, b.lam, b.Wm, b.Wc)

    def sigma_points(self, z, P):
        return self.backend.sigma_points(z, P)
