"""The model interface shared by the simulators and the estimators.

A plant model is a continuous-time system ``dx/dt = f(x, u, p)`` with a measurement
``y = h(x, p)``, where ``x`` are states, ``u`` known inputs (held constant over a sample,
zero-order hold) and ``p`` the *exogenous parameters*: faults and unknown inputs (for the
actuator ``f_a``, ``f_s`` and the load ``Q_l``). The simulator drives ``p`` with the true
fault signals; the EKF parameter estimator augments its state with a chosen subset of ``p``
(the seed's θ) and keeps the others at zero. Every model supplies its Jacobians once, here,
and both users call the same functions (seed eq. 4).

All functions accept a leading batch dimension on ``x``/``u``/``p`` (last axis = vector),
so Monte-Carlo simulation runs many seeds at once with the same code.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class StateSpaceModel:
    """Base class: names, dynamics ``f``, measurement ``h`` and their Jacobians."""

    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    param_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    #: True when ``f`` is differentiable everywhere (required by the EKF).
    smooth: bool = True
    #: Units of load Q_l whose step gives the same measured signal as a unit step of the
    #: current fault f_a (N·Kq N·m per A on a rigid gear); 0 where the model's dynamics tell
    #: the two apart. The detector then reports a current alarm as ambiguous.
    rigid_load_factor: float = 0.0

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def np_(self) -> int:
        return len(self.param_names)

    @property
    def ny(self) -> int:
        return len(self.output_names)

    def f(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobians(self, x: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Return ``(A, Bp, Bu)`` = (∂f/∂x, ∂f/∂p, ∂f/∂u) at one point (no batch)."""
        raise NotImplementedError

    def h(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def h_jacobians(self, x: np.ndarray, p: np.ndarray):
        """Return ``(Cx, Cp)`` = (∂h/∂x, ∂h/∂p) at one point (seed eq. 3, 8)."""
        raise NotImplementedError

    def index(self, name: str) -> int:
        return self.state_names.index(name)


@dataclass(frozen=True)
class Integrator:
    """Fixed-step integration of ``f`` over one sample with the input held (ZOH).

    ``method`` is ``"rk4"`` (classical Runge–Kutta) or ``"euler"``; ``substeps`` sub-steps
    per call. Works on batched states.
    """

    method: str = "rk4"
    substeps: int = 20

    def __post_init__(self):
        if self.method not in ("rk4", "euler"):
            raise ValueError(f"integration method must be 'rk4' or 'euler', not {self.method!r}")
        if int(self.substeps) < 1:
            raise ValueError(f"integration substeps must be >= 1, not {self.substeps!r}")

    def __call__(self, model: StateSpaceModel, x, u, p, dt: float):
        n = int(self.substeps)
        h = dt / n
        f = model.f
        if self.method == "euler":
            for _ in range(n):
                x = x + h * f(x, u, p)
            return x
        for _ in range(n):
            k1 = f(x, u, p)
            k2 = f(x + 0.5 * h * k1, u, p)
            k3 = f(x + 0.5 * h * k2, u, p)
            k4 = f(x + h * k3, u, p)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x


def numerical_jacobians(model: StateSpaceModel, x, u, p, eps: float = 1e-6):
    """Central finite-difference (A, Bp, Bu); used by tests and by non-smooth models."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    p = np.asarray(p, float)

    def jac(fun, v):
        cols = []
        for i in range(v.size):
            d = np.zeros_like(v)
            d[i] = eps * max(1.0, abs(v[i]))
            cols.append((fun(v + d) - fun(v - d)) / (2 * d[i]))
        return np.stack(cols, axis=-1) if cols else np.zeros((model.nx, 0))

    A = jac(lambda v: model.f(v, u, p), x)
    Bp = jac(lambda v: model.f(x, u, v), p)
    Bu = jac(lambda v: model.f(x, v, p), u)
    return A, Bp, Bu
