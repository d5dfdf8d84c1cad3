"""Compiled (numba) EKF step of the rotor: the plain path's operations in two kernels.

``ParameterEKF`` on a :class:`~fdi_ros.models.rotor.RotorModel` predicts through the model's
exact discretisation (``_predict_discrete``: the interpolated bearing map of
:class:`~fdi_ros.models.rotor.BearingDiscretization`, Φ and ∂x⁺/∂p, ``P⁻ = ΦPΦᵀ + Qd``) and
updates with the Joseph form (``ParameterEKF.update``, with the θ-bound projection). On the
shipped preset (48 states, 4 outputs) the products are small and most of the ~0.2 ms per
step went to ~60 NumPy calls and Python glue (cProfile, docs/ROTOR.md "Speed").
:class:`RotorKernel` does the same operations inside two ``njit`` functions: the
interpolation ``(Φ + ΔΦ) + w·S`` per moved bearing, the force phasor, the Jacobian columns,
``(Φ P) Φᵀ + Qd`` with the full 48×48 Φ, the gain from ``solve(S, PHᵀᵀ)``, the θ-bound
projection (before the covariance update, as the plain path), and the Joseph form
``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` — evaluated factored, ``A = P − K (H P)``, ``A − (A Hᵀ) Kᵀ +
K R Kᵀ`` (the same expression; H selects states, so H P and A Hᵀ are rows and columns:
O(n²·ny) instead of two n³ products). The grid cells, Qd and the caches stay in the Python
objects of the plain path, so both paths share them. The products go through BLAS/LAPACK
(numba's via scipy's), so the results equal the plain path to round-off, not bit for bit
(``test/test_rotor_jit.py``: to 1e-9 of each component's range over the shipped bags; seen:
≤ 1.4e-11 for z, 2.5e-13 for σ). Per step (bearing-drop bag, load ~1): 98 µs against
198 µs for the plain path (kernels 34 + 26 µs, the rest ``ParameterEKF.step``'s checks).

Selected by ``backend: numba`` (or ``auto`` when numba is installed) in the estimator
configuration of a ``model: rotor`` preset; ``config/rotor.yaml`` sets ``auto``.
"""
from __future__ import annotations

import math

import numpy as np

try:  # optional dependency (extra 'fast')
    import numba as _nb
except ImportError:  # pragma: no cover - depends on the environment
    _nb = None


def available() -> bool:
    return _nb is not None


def _predict_py(z, P, Phi0, Gam0, oP, oG, sP, sG, w, moved, tk, u, theta_idx, np_, eth, Qd):
    nx = Phi0.shape[0]
    n = z.shape[0]
    nt = n - nx
    nb = oP.shape[0]
    x = z[:nx].copy()
    th = z[nx:].copy()
    p = np.zeros(np_)
    for j in range(nt):
        p[theta_idx[j]] = th[j]
    Phi = Phi0
    Gam = Gam0
    for j in range(nb):
        if moved[j]:
            Phi = Phi + oP[j] + w[j] * sP[j]
            Gam = Gam + oG[j] + w[j] * sG[j]
    t0 = tk[0] + p[0]
    t1 = tk[1] + p[1]
    F = np.empty(2)
    F[0] = t0 * u[0] - t1 * u[1]
    F[1] = t1 * u[0] + t0 * u[1]
    Bp = np.empty((nx, np_))
    cu = np.empty((2, 2))
    cu[0, 0] = u[0]
    cu[0, 1] = -u[1]
    cu[1, 0] = u[1]
    cu[1, 1] = u[0]
    Bp[:, :2] = np.dot(Gam, cu)
    for j in range(nb):
        Bp[:, 2 + j] = np.dot(sP[j], x) + np.dot(sG[j], F)
    Phf = np.zeros((n, n))
    Phf[:nx, :nx] = Phi
    for j in range(nt):
        Phf[:nx, nx + j] = Bp[:, theta_idx[j]]
        Phf[nx + j, nx + j] = eth[j]
    zn = np.empty(n)
    zn[:nx] = np.dot(Phi, x) + np.dot(Gam, F)
    for j in range(nt):
        zn[nx + j] = eth[j] * th[j]
    Pn = np.dot(np.dot(Phf, P), np.ascontiguousarray(Phf.T)) + Qd
    Pn = 0.5 * (Pn + Pn.T)
    return zn, Pn


def _update_py(z, P, H, HT, meas_idx, R, y, tmin, tmax, bounded):
    n = z.shape[0]
    ny = y.shape[0]
    nt = tmin.shape[0]
    nx = n - nt
    r = np.empty(ny)
    for i in range(ny):
        r[i] = y[i] - z[meas_idx[i]]
    PHt = np.empty((n, ny))              # P Hᵀ, H a selection (checked by RotorKernel)
    for i in range(ny):
        PHt[:, i] = P[:, meas_idx[i]]
    S = np.empty((ny, ny))
    for i in range(ny):
        S[i, :] = PHt[meas_idx[i], :]
    S = S + R
    S = 0.5 * (S + S.T)
    K = np.ascontiguousarray(np.linalg.solve(S, np.ascontiguousarray(PHt.T)).T)
    z = z + np.dot(K, r)
    if bounded:
        for j in range(nt):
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
            Pi = P[:, i].copy()
            z = z - Pi * ((v - b) / Pi[i])
            z[i] = b
            P = P - np.outer(Pi, Pi) / Pi[i]
            P = 0.5 * (P + P.T)
    # Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ, factored: A = (I − KH) P = P − K (H P),
    # A (I − KH)ᵀ = A − (A Hᵀ) Kᵀ; with H a selection of states, H P and A Hᵀ are rows and
    # columns of P and A, so O(n²·ny) instead of two n³ products (the same expression)
    HP = np.empty((ny, n))
    for i in range(ny):
        HP[i, :] = P[meas_idx[i], :]
    A = P - np.dot(K, HP)
    AHt = np.empty((n, ny))
    for i in range(ny):
        AHt[:, i] = A[:, meas_idx[i]]
    KT = np.ascontiguousarray(K.T)
    Pn = A - np.dot(AHt, KT) + np.dot(np.dot(K, R), KT)
    Pn = 0.5 * (Pn + Pn.T)
    nis = np.dot(r, np.linalg.solve(S, r))
    return z, Pn, r, S, nis


if _nb is not None:
    _predict = _nb.njit(cache=True)(_predict_py)
    _update = _nb.njit(cache=True)(_update_py)
else:  # pragma: no cover
    _predict = _update = None


class RotorKernel:
    """The compiled predict/update of one ``ParameterEKF`` on a rotor model (see module doc).
    ``predict(u, dt)`` and ``update(y)`` replace the plain ``_predict_discrete`` and
    ``update`` (same inputs, same effect on ``ekf.z``/``ekf.P``, same return)."""

    def __init__(self, ekf):
        if _nb is None:
            raise ValueError("backend: 'numba' requested but numba is not installed")
        self.ekf = ekf
        m = ekf.model
        c = ekf.config
        nx, nt = ekf.nx, ekf.nt
        self.theta_idx = np.ascontiguousarray(ekf.theta_idx, dtype=np.int64)
        self.np_ = int(m.np_)
        Cx, Cp = m.h_jacobians(np.zeros(nx), np.zeros(self.np_))
        self.H = np.ascontiguousarray(np.hstack([Cx, Cp[:, ekf.theta_idx]]), dtype=float)
        self.HT = np.ascontiguousarray(self.H.T)
        self.meas_idx = np.ascontiguousarray(m.meas_idx, dtype=np.int64)
        # the update reads y − x[meas_idx]: the model's h must be that selection
        if not (np.array_equal(self.H[:, :nx], _selection(self.meas_idx, nx))
                and not np.any(self.H[:, nx:])):
            raise ValueError("rotor kernel: h is not a selection of the states")
        self.R = np.ascontiguousarray(c.R, dtype=float)
        self.bounded = c.theta_min is not None
        self.tmin = np.ascontiguousarray(c.theta_min if self.bounded else np.full(nt, -np.inf), float)
        self.tmax = np.ascontiguousarray(c.theta_max if self.bounded else np.full(nt, np.inf), float)
        self._stacks: dict = {}
        self._base: dict = {}       # id(discretisation) -> (it, contiguous Φ, Γ, θ_known)
        nb = m.n_bearing_params
        self._nb = nb
        self._empty = np.zeros((0, nx, nx)), np.zeros((0, nx, 2))

    def _cells(self, d, delta):
        """Stacked (offsets, slopes) of the grid cells of ``delta`` (as ``matrices``)."""
        gs = []
        w = np.zeros(len(delta))
        moved = np.zeros(len(delta), np.bool_)
        for j in range(len(delta)):
            dj = float(delta[j])
            g = math.floor(dj / d.grid)
            gs.append(g)
            if dj != 0.0:
                moved[j] = True
                w[j] = dj - g * d.grid
        key = (id(d), tuple(gs))
        st = self._stacks.get(key)
        if st is None:
            cells = [d._cell(j, g) for j, g in enumerate(gs)]
            st = tuple(np.ascontiguousarray(np.stack([c[i] for c in cells])) for i in range(4))
            if len(self._stacks) > 64:
                self._stacks.clear()
            self._stacks[key] = st
        return st, w, moved

    def predict(self, u, dt) -> None:
        ekf = self.ekf
        nx = ekf.nx
        d = ekf.model.discretize(dt)
        u = np.ascontiguousarray(u, dtype=float)
        if self._nb:
            p = ekf._p_full(ekf.z[nx:])
            (oP, oG, sP, sG), w, moved = self._cells(d, p[2:])
        else:
            oP, oG = sP, sG = self._empty
            w, moved = np.zeros(0), np.zeros(0, np.bool_)
        eth = np.exp(ekf.Ftheta * dt)
        Qd = ekf._discrete_noise(u, dt)
        base = self._base.get(id(d))
        if base is None or base[0] is not d:
            base = (d, np.ascontiguousarray(d.Phi, dtype=float), np.ascontiguousarray(d.Gamma, dtype=float),
                    np.ascontiguousarray(d.theta_known, dtype=float))
            if len(self._base) > 16:
                self._base.clear()
            self._base[id(d)] = base
        ekf.z, ekf.P = _predict(np.ascontiguousarray(ekf.z), np.ascontiguousarray(ekf.P), base[1], base[2],
                                oP, oG, sP, sG, w, moved, base[3], u, self.theta_idx, self.np_, eth,
                                np.ascontiguousarray(Qd))

    def update(self, y):
        ekf = self.ekf
        y = np.ascontiguousarray(y, dtype=float)
        ekf.z, ekf.P, r, S, nis = _update(np.ascontiguousarray(ekf.z), np.ascontiguousarray(ekf.P), self.H, self.HT, self.meas_idx, self.R, y,
                                          self.tmin, self.tmax, self.bounded)
        return r, S, float(nis)


def _selection(idx, n):
    C = np.zeros((len(idx), n))
    C[np.arange(len(idx)), idx] = 1.0
    return C


def kernel_for(ekf):
    """``RotorKernel`` per ``config.backend`` (``numba``: required; ``auto``: if numba is
    installed), or None (the plain path)."""
    backend = getattr(ekf.config, "backend", "numpy")
    if backend == "numpy" or (backend == "auto" and _nb is None):
        return None
    return RotorKernel(ekf)
