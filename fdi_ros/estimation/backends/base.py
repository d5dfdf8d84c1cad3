"""The backend protocol of :class:`~fdi_ros.estimation.ekf.ParameterEKF` and what backends share.

``ParameterEKF`` does the checks, the time handling (Δt, max_gap), the divergence guard, the
load compensation ℓ and the assembly of the :class:`StepResult`, once; a backend does the
arithmetic of seed eq. 2–11 on the augmented state ``z = [x; θ]`` and its covariance P:

* ``predict(z, P, u, dt, ell) -> (z⁻, P⁻)`` — eq. 2–6 with the command u held over dt and ℓ,
  the load carried in f_a (the soft model's known fourth input), held too;
* ``update(z, P, y, ell) -> (z⁺, P⁺, r, S, NIS)`` — eq. 7–11: the gain, the estimate, the
  θ-bound projection when the configuration has bounds, then the Joseph form;

and optionally, for speed (``None`` when absent):

* ``step(z, P, u, un, y, dt, predict, ell, out) -> NIS`` — predict (when ``predict``) and
  update in one call, in place on z and P, writing ``[z⁺, σ, r, S, NIS, flag]`` into ``out``
  (:func:`out_layout`); flag 1: z⁺, P⁺ and NIS finite; 0: not (NIS returned as NaN); −1:
  y or the new command ``un`` not finite, nothing touched (NaN returned): the caller then
  raises its own error;
* ``run(t, Y, U, z, P) -> (Z, SIG, NIS, INN, ell) | None`` — a whole stream from a freshly
  reset filter (z, P updated in place), equal sample by sample to ``step``; None when it
  cannot (the caller steps instead and z, P are as given).

A backend is built from a :class:`FilterSpec` (the model, the configuration and the derived
sizes and maps) and imports nothing from ``ekf.py``. This module holds the spec, the
sub-step rule and the output layout: the pieces every backend language shares.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol

import numpy as np


def n_substeps(substeps, dt, T):
    """Integration sub-steps over an interval dt: ``substeps`` per sample time T, at least
    one (``ceil(substeps·dt/T)``, with 1e-9 of slack against the rounding of dt). Pure
    arithmetic: the compiled backends compile this same function."""
    return max(1, int(math.ceil(substeps * dt / T - 1e-9)))


@dataclass(frozen=True)
class FilterSpec:
    """What a backend needs to know about one filter: the model and configuration, the sizes
    ``nx`` (model states), ``nt`` (estimated θ), ``n = nx + nt``, ``theta_idx`` (the slots of
    θ in the model's parameter vector p), ``Ftheta`` (the continuous θ dynamics, diagonal:
    ``e^{Fθ T} = 1 − theta_decay``), ``T`` (sample time) and ``with_ell`` (load
    compensation on: p carries ℓ as a fourth entry)."""

    config: Any
    model: Any
    nx: int
    nt: int
    theta_idx: np.ndarray
    Ftheta: np.ndarray
    T: float
    with_ell: bool

    @property
    def n(self) -> int:
        return self.nx + self.nt

    def p_full(self, theta, ell: float = 0.0) -> np.ndarray:
        """The model's parameter vector p with θ in its slots, the others zero, and ℓ as the
        optional known fourth entry (load compensation)."""
        m = self.model
        if not self.with_ell:
            p = np.zeros(m.np_)
        else:
            p = np.zeros(m.np_ + 1)
            p[-1] = ell
        p[self.theta_idx] = theta
        return p

    @property
    def bounded(self) -> bool:
        """θ bounds configured with at least one finite value (else the projection is a no-op)."""
        c = self.config
        return c.theta_min is not None and bool(
            np.any(np.isfinite(c.theta_min)) or np.any(np.isfinite(np.asarray(c.theta_max, float))))


def out_layout(n: int, ny: int):
    """Slices of the packed step output ``[z⁺ (n), σ (n), r (ny), S (ny²), NIS, flag]``:
    (z, σ, r, S, index of NIS, index of the flag, total length)."""
    i_r, i_S = 2 * n, 2 * n + ny
    i_nis = i_S + ny * ny
    return slice(0, n), slice(n, i_r), slice(i_r, i_S), slice(i_S, i_nis), i_nis, i_nis + 1, i_nis + 2


class Backend(Protocol):
    """The arithmetic of one filter (see the module doc)."""

    name: str
    step: Optional[Callable[..., float]]
    run: Optional[Callable[..., Any]]

    def predict(self, z: np.ndarray, P: np.ndarray, u: np.ndarray, dt: float,
                ell: float) -> tuple[np.ndarray, np.ndarray]: ...

    def update(self, z: np.ndarray, P: np.ndarray, y: np.ndarray,
               ell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]: ...
