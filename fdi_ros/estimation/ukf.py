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
For a linear model the UKF equals the Kalman filter exactly (tested).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ..models.base import Integrator
from .ekf import ParameterEKF, _Aug


class UnscentedEstimator(ParameterEKF):
    """UKF with the :class:`ParameterEKF` configuration and interface."""

    def __init__(self, config, model=None, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)
        super().__init__(config, model)
        n = self.n
        lam = self.alpha ** 2 * (n + self.kappa) - n
        if not n + lam > 0:
            raise ValueError(f"UKF scaling gives n+λ = {n + lam:.3g} <= 0; raise alpha or kappa")
        self.lam = lam
        self.Wm = np.full(2 * n + 1, 0.5 / (n + lam))
        self.Wc = self.Wm.copy()
        self.Wm[0] = lam / (n + lam)
        self.Wc[0] = self.Wm[0] + 1.0 - self.alpha ** 2 + self.beta

    # ---------------------------------------------------------------- sigma points
    def _sqrt(self, P):
        S = (self.n + self.lam) * 0.5 * (P + P.T)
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

    # ---------------------------------------------------------------- noise
    def _process_noise(self, u, dt):
        # LTI model with an exact hook: cache per dt
        return self._discrete_noise(u, dt, cache=hasattr(self.model, "discretize"))

    # ---------------------------------------------------------------- steps
    def _propagate(self, Z, u, dt):
        nx = self.nx
        X, TH = Z[:, :nx], Z[:, nx:]
        P = np.zeros((Z.shape[0], self.model.np_))
        P[:, self.theta_idx] = TH
        if hasattr(self.model, "discretize"):
            Xn = self.model.discretize(dt).step(X, u, P)
            return np.hstack([Xn, np.exp(self.Ftheta * dt) * TH])
        c = self.config
        steps = max(1, int(math.ceil(c.substeps * dt / self.T - 1e-9)))
        integ = Integrator(c.integrator, steps)
        aug = _Aug(self)
        return np.stack([integ(aug, z, u, None, dt) for z in Z])

    def predict(self, u: np.ndarray, dt: float) -> None:
        u = np.asarray(u, float)
        Z = self.sigma_points(self.z, self.P)
        Zp = self._propagate(Z, u, dt)
        m, P, _ = self._moments(Zp)
        P = P + self._process_noise(u, dt)
        self.z = m
        self.P = 0.5 * (P + P.T)

    def update(self, y: np.ndarray):
        c = self.config
        nx = self.nx
        Z = self.sigma_points(self.z, self.P)
        Pp = np.zeros((Z.shape[0], self.model.np_))
        Pp[:, self.theta_idx] = Z[:, nx:]
        Y = self.model.h(Z[:, :nx], Pp)
        yhat = self.Wm @ Y
        DY = Y - yhat
        DZ = Z - self.Wm @ Z
        S = (DY * self.Wc[:, None]).T @ DY + c.R
        S = 0.5 * (S + S.T)
        Pzy = (DZ * self.Wc[:, None]).T @ DY
        K = np.linalg.solve(S, Pzy.T).T
        r = np.asarray(y, float) - yhat
        self.z = self.z + K @ r
        P = self.P - K @ S @ K.T
        self.P = 0.5 * (P + P.T)
        nis = float(r @ np.linalg.solve(S, r))
        return r, S, nis
