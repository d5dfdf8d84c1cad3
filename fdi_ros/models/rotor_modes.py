"""Damped lateral modes of the rotor at a speed: frequency, damping ratio and whirl direction.

Solves the quadratic eigenproblem of ``M q̈ + (C + Ω G) q̇ + K q = 0`` through its first-
order form ``λ z = A z`` (``z = [q; q̇]``). For every eigenvalue ``λ = −ζω_n ± iω_d`` with
ω_d > 0 it reports the damped natural frequency ``f = ω_d/2π`` [Hz], the damping ratio
``ζ = −Re λ/|λ|`` and the whirl of the translational mode shape ``(Y_k, Z_k)``: the whirl
index ``κ = 2 Σ Im(Y_k Z̄_k) / Σ(|Y_k|² + |Z_k|²)`` ∈ [−1, 1] is +1 for a circular orbit
turning with the spin (+x, from y towards z: *forward*), −1 for *backward*, 0 for a planar
(straight-line) orbit, as with anisotropic bearings at standstill.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import eig

from .rotor import RotorMatrices, RotorParams, build_matrices


@dataclass
class Mode:
    f_hz: float          # damped natural frequency [Hz]
    zeta: float          # damping ratio
    whirl: str           # "forward" | "backward" | "planar"
    kappa: float         # whirl index in [−1, 1]
    f_undamped_hz: float  # |λ|/2π [Hz]

    def as_dict(self) -> dict:
        return asdict(self)


def whirl_index(Y: np.ndarray, Z: np.ndarray) -> float:
    den = float(np.sum(np.abs(Y) ** 2 + np.abs(Z) ** 2))
    return 0.0 if den == 0 else float(2.0 * np.sum(np.imag(Y * np.conj(Z))) / den)


def damped_modes(mats: RotorMatrices, Omega: float, n_modes: int = 8, planar_tol: float = 0.02):
    """The ``n_modes`` lowest damped modes of ``mats`` at speed ``Omega`` [rad/s]."""
    n = mats.ndof
    Minv = np.linalg.inv(mats.M)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Minv @ mats.K
    A[n:, n:] = -Minv @ (mats.C + Omega * mats.G)
    lam, V = eig(A)
    keep = np.where(lam.imag > 1e-9 * np.abs(lam).max())[0]
    keep = keep[np.argsort(lam.imag[keep])][:n_modes]
    names = mats.dof_names
    iy = np.array([i for i, s in enumerate(names) if s.endswith("_y")])
    iz = np.array([i for i, s in enumerate(names) if s.endswith("_z")])
    out = []
    for j in keep:
        l = lam[j]
        v = V[:n, j]
        kap = whirl_index(v[iy], v[iz])
        w = "planar" if abs(kap) < planar_tol else ("forward" if kap > 0 else "backward")
        out.append(Mode(f_hz=float(l.imag / (2 * np.pi)), zeta=float(-l.real / abs(l)), whirl=w,
                        kappa=kap, f_undamped_hz=float(abs(l) / (2 * np.pi))))
    return out


def rotor_modes(params: RotorParams | None = None, rpm: float | None = None, n_modes: int = 8,
                reduction: str | None = None):
    """Damped modes of the ROTOR.md rotor (or ``params``) at ``rpm`` (default its own)."""
    q = params or RotorParams()
    rpm = q.rpm if rpm is None else rpm
    return damped_modes(build_matrices(q, reduction), rpm * 2 * np.pi / 60.0, n_modes)
