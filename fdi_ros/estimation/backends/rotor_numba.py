"""The compiled (numba) backend of :class:`~fdi_ros.estimation.ekf.ParameterEKF` for the rotor.

The NumPy backend predicts the rotor through the model's exact discretisation
(:class:`~fdi_ros.models.rotor.BearingDiscretization`: the interpolated bearing map, Φ and
∂x⁺/∂p, ``P⁻ = ΦPΦᵀ + Qd``) and updates with the Joseph form and the θ-bound projection.
On the shipped preset (48 states, 4 outputs) the products are small and most of a plain
step goes to NumPy calls and Python glue. :class:`RotorNumba` does the same operations in
compiled code: the prediction kernel :func:`_predict` (the interpolation ``(Φ + ΔΦ) + w·S``
per moved bearing, the force phasor, the Jacobian columns, ``(Φ P) Φᵀ + Qd`` with the full
Φ) and the update :func:`.numba_kernels.joseph_update` (shared with the actuator backend;
H selects states, so its products skip to O(n²·ny)). The grid cells and Qd come from the
model's discretisation objects and the NumPy backend (:meth:`~.numpy_backend.NumpyBackend.discrete_noise`),
so both backends share them. The products of the prediction go through BLAS, so the results
equal the NumPy backend's to round-off, not bit for bit (``test/test_rotor_jit.py``: 1e-9
of each component's range over the shipped bags).

Selected by ``backend: numba`` (or ``auto`` when numba is installed) in the estimator
configuration of a ``model: rotor`` preset; ``config/rotor.yaml`` sets ``auto``.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit_cache import guard as _jit_guard
from .base import FilterSpec, out_layout
from .numba_kernels import available, joseph_update, joseph_ws_size, njit
from .numpy_backend import NumpyBackend


@njit(cache=True)
def _predict(z, P, Phi0, Gam0, oP, oG, sP, sG, w, moved, tk, u, theta_idx, np_, eth, Qd):
    """Seed eq. 2–6 through the exact discretisation: Φ, Γ of the moved bearing cells
    ``Φ₀ + ΔΦ + w·S``, the rotating force phasor F of θ_known + θ, ``x⁺ = Φ x + Γ F``,
    ``θ⁺ = e^{FθΔt} θ``, the Jacobian columns ∂x⁺/∂θ, ``P⁻ = ½(M + Mᵀ)``, ``M = Φ_f P Φ_fᵀ + Qd``:
    returns (z⁻, P⁻)."""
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




def _selection(idx, n):
    C = np.zeros((len(idx), n))
    C[np.arange(len(idx)), idx] = 1.0
    return C




class RotorNumba:
    """The compiled predict/update of one filter on a rotor model (see the module doc)."""

    name = "numba"
    step = None
    run = None

    def __init__(self, spec: FilterSpec):
        if not available():
            raise ValueError("backend: 'numba' requested but numba is not installed")
        self.spec = spec
        m = spec.model
        c = spec.config
        nx, nt = spec.nx, spec.nt
        self.theta_idx = np.ascontiguousarray(spec.theta_idx, dtype=np.int64)
        self.np_ = int(m.np_)
        Cx, Cp = m.h_jacobians(np.zeros(nx), np.zeros(self.np_))
        self.H = np.ascontiguousarray(np.hstack([Cx, Cp[:, spec.theta_idx]]), dtype=float)
        meas_idx = np.asarray(m.meas_idx, dtype=np.int64)
        # the update takes h = H z: the model's h must be that selection of the states
        if not (np.array_equal(self.H[:, :nx], _selection(meas_idx, nx))
                and not np.any(self.H[:, nx:])):
            raise ValueError("rotor kernel: h is not a selection of the states")
        self.R = np.ascontiguousarray(c.R, dtype=float)
        self.bounded = c.theta_min is not None
        self.tmin = np.ascontiguousarray(c.theta_min if self.bounded else np.full(nt, -np.inf), float)
        self.tmax = np.ascontiguousarray(c.theta_max if self.bounded else np.full(nt, np.inf), float)
        n, ny = spec.n, self.H.shape[0]
        self._W = np.zeros(joseph_ws_size(n, ny))
        self._out = np.zeros(out_layout(n, ny)[-1])
        self._n, self._ny = n, ny
        self._numpy = NumpyBackend(spec)       # Qd (discrete_noise), cached per Δt
        self._stacks: dict = {}
        self._base: dict = {}       # id(discretisation) -> (it, contiguous Φ, Γ, θ_known)
        self._nb = m.n_bearing_params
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

    def predict(self, z, P, u, dt, ell=0.0):
        s = self.spec
        nx = s.nx
        d = s.model.discretize(dt)
        u = np.ascontiguousarray(u, dtype=float)
        if self._nb:
            p = s.p_full(z[nx:], ell)
            (oP, oG, sP, sG), w, moved = self._cells(d, p[2:])
        else:
            oP, oG = sP, sG = self._empty
            w, moved = np.zeros(0), np.zeros(0, np.bool_)
        eth = np.exp(s.Ftheta * dt)
        Qd = self._numpy.discrete_noise(z, u, dt, ell=ell)
        base = self._base.get(id(d))
        if base is None or base[0] is not d:
            base = (d, np.ascontiguousarray(d.Phi, dtype=float), np.ascontiguousarray(d.Gamma, dtype=float),
                    np.ascontiguousarray(d.theta_known, dtype=float))
            if len(self._base) > 16:
                self._base.clear()
            self._base[id(d)] = base
        return _predict(np.ascontiguousarray(z), np.ascontiguousarray(P), base[1], base[2],
                        oP, oG, sP, sG, w, moved, base[3], u, self.theta_idx, self.np_, eth,
                        np.ascontiguousarray(Qd))

    def update(self, z, P, y, ell=0.0):
        z = np.array(z, float)
        P = np.array(P, float)
        n, ny = self._n, self._ny
        r = np.empty(ny)
        S = np.empty((ny, ny))
        nis, _ = joseph_update(z, P, np.ascontiguousarray(y, dtype=float), self.H, self.R,
                               self.tmin, self.tmax, self.bounded, self.spec.nx, self._W, r, S)
        return z, P, r, S, float(nis)


# the cached update kernel is numba_kernels' (guarded there); this module's own kernel
# inlines nothing from other files, the guard binds it to this file's bytes
_jit_guard(globals())
