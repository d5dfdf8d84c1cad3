"""Closed-loop simulation of the actuator benchmark: plant, digital position PI, noises, faults.

At every sample k (time kT) the sensors are read (``n_m,y = n_m + v_n``,
``s_m = α·s0 + f_s + v_s``), the digital position PI computes the speed command
``n_ref[k] = sat(Kp·(e_p + T/Tip·Σe_p), ±nmax)`` from the *measured* (possibly faulty)
position, and ``n_ref[k] + v_d`` is held on the drive until the next sample while the
plant is integrated with sub-steps (RK4 for the smooth models, the complex model's own
small-step scheme otherwise). Faults and load are evaluated at every sub-step, so onsets
need not fall on the sample grid. Runs a batch of seeds at once; each seed's noise comes
from its own generator, so a run is reproducible whatever the batch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.actuator import ActuatorParams, make_model
from ..models.base import Integrator
from .scenario import Scenario


@dataclass
class SimResult:
    """One simulated data set. Arrays have shape (K,) or (K, n) for K samples."""

    scenario: Scenario
    t: np.ndarray          # sample times [s]
    n_m_meas: np.ndarray   # measured motor speed [rad/s]
    s_m_meas: np.ndarray   # measured position (scaled by α, with f_s) [rad]
    n_ref: np.ndarray      # speed command computed at the sample [rad/s]
    x_true: np.ndarray     # true states at the sample (6 columns, seed eq. 12 order)
    f_a: np.ndarray        # true current fault [A]
    f_s: np.ndarray        # true sensor fault [rad]
    Q_l: np.ndarray        # true load torque [N·m]

    state_names = ("n_f", "i2", "n_m", "n_l", "s0", "s_l")


def _substeps(model_kind: str) -> int:
    return {"linear": 10, "soft": 20, "complex": 200}[model_kind]


def simulate(scenarios, params: ActuatorParams | None = None, substeps: int | None = None,
             backend: str = "auto"):
    """Simulate one scenario or a list of scenarios sharing model kind, duration and T.

    ``backend``: ``numpy`` (the batched NumPy loop), ``numba`` (the compiled per-seed loop of
    :mod:`fdi_ros.sim.complex_jit` for the complex model; an error without numba) or
    ``auto`` (numba for the complex model when installed). Both give the same data
    (``test/test_sim_jit.py``). Returns a :class:`SimResult` (single scenario) or a list.
    """
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"simulation backend must be 'auto', 'numpy' or 'numba', not {backend!r}")
    single = isinstance(scenarios, Scenario)
    scs = [scenarios] if single else list(scenarios)
    kinds = {s.model for s in scs}
    if len(kinds) != 1 or len({(s.duration, s.T) for s in scs}) != 1:
        raise ValueError("a batch must share model kind, duration and sample time")
    kind = kinds.pop()
    q = params or ActuatorParams()
    T = scs[0].T
    if abs(T - q.T) > 1e-12:
        q = q.with_(T=T)
    model = make_model(kind, q)
    nsub = int(substeps or _substeps(kind))
    K = scs[0].n_samples
    B = len(scs)

    v_n = np.empty((B, K)); v_s = np.empty((B, K)); v_d = np.empty((B, K))
    for b, s in enumerate(scs):
        rng = np.random.default_rng(s.seed)
        v_n[b] = s.sigma_n * rng.standard_normal(K)
        v_s[b] = s.sigma_s * rng.standard_normal(K)
        v_d[b] = s.sigma_d * rng.standard_normal(K)

    nx_full = 6
    x = np.zeros((B, model.nx))
    esum = np.zeros(B)
    out = {k: np.zeros((B, K)) for k in ("n_m", "s_m", "n_ref", "f_a", "f_s", "Q_l")}
    xs = np.zeros((B, K, nx_full))
    h = T / nsub

    # exogenous parameters p = [f_a, f_s(=0: it enters the measurement), Q_l] on the sub-step grid
    tgrid = np.arange(K)[:, None] * T + np.arange(nsub)[None, :] * h
    P = np.zeros((B, K, nsub, 3))
    for b, s in enumerate(scs):
        P[b, :, :, 0] = s.f_a(tgrid)
        P[b, :, :, 2] = s.load(tgrid)
    s_ref_all = np.stack([s.s_ref(np.arange(K) * T) for s in scs])
    f_s_all = np.stack([s.f_s(np.arange(K) * T) for s in scs])

    from . import complex_jit
    if kind == "complex" and (backend == "numba" or (backend == "auto" and complex_jit.available())):
        if not complex_jit.available():
            raise ValueError("simulation backend 'numba' requested but numba is not installed")
        c = complex_jit.param_array(q, model)
        for b in range(B):
            complex_jit.run_complex(c, T / q.Tip, h, nsub, s_ref_all[b], f_s_all[b], v_n[b],
                                    v_s[b], v_d[b], np.ascontiguousarray(P[b, :, :, 0]),
                                    np.ascontiguousarray(P[b, :, :, 2]), out["n_m"][b],
                                    out["s_m"][b], out["n_ref"][b], xs[b])
            out["f_s"][b] = f_s_all[b]
            out["f_a"][b] = P[b, :, 0, 0]
            out["Q_l"][b] = P[b, :, 0, 2]
    else:
        for k in range(K):
            t = k * T
            xf = _full_state(kind, x, q)
            f_s = f_s_all[:, k]
            s_m = q.alpha * xf[:, 4] + f_s + v_s[:, k]
            n_m = xf[:, 2] + v_n[:, k]
            s_ref = s_ref_all[:, k]
            e_p = s_ref - s_m
            esum += e_p
            n_ref = np.clip(q.Kp * (e_p + (T / q.Tip) * esum), -q.nmax, q.nmax)
            out["n_m"][:, k] = n_m
            out["s_m"][:, k] = s_m
            out["n_ref"][:, k] = n_ref
            out["f_s"][:, k] = f_s
            pk = P[:, k, 0]
            out["f_a"][:, k] = pk[:, 0]
            out["Q_l"][:, k] = pk[:, 2]
            xs[:, k] = xf
            u = (n_ref + v_d[:, k])[:, None]
            if kind == "complex":
                for j in range(nsub):
                    x = model.step(x, u, P[:, k, j], h)
            else:
                # faults/load are piecewise constant; integrate sub-step by sub-step so a step
                # inside the sample is applied at the right sub-step
                one = Integrator("rk4", 1)
                for j in range(nsub):
                    x = one(model, x, u, P[:, k, j], h)
    results = []
    for b, s in enumerate(scs):
        results.append(SimResult(
            scenario=s, t=np.arange(K) * T, n_m_meas=out["n_m"][b], s_m_meas=out["s_m"][b],
            n_ref=out["n_ref"][b], x_true=xs[b], f_a=out["f_a"][b], f_s=out["f_s"][b],
            Q_l=out["Q_l"][b]))
    return results[0] if single else results


def _full_state(kind: str, x: np.ndarray, q: ActuatorParams) -> np.ndarray:
    """Map a model's states onto the six benchmark states (linear: rigid gear)."""
    if x.shape[-1] == 6:
        return x
    i2, n_m, s0 = x[:, 0], x[:, 1], x[:, 2]
    return np.stack([np.full_like(n_m, np.nan), i2, n_m, n_m / q.N, s0, s0], axis=-1)
