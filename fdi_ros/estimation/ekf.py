"""Continuous–discrete EKF parameter estimator over any :class:`StateSpaceModel` (seed eq. 2–11).

The state is augmented with the fault parameters to estimate, ``z = [x; θ]`` (eq. 2), where
θ is a chosen subset of the model's exogenous parameters (the others are held at zero,
e.g. the unknown load). Per measurement interval the filter

1. integrates ``dz/dt = [f(x, u, θ); Fθ·θ]`` from t_k to t_{k+1} with the input u held
   (eq. 2, step 2; RK4 or Euler with sub-steps scaled to the interval length),
2. forms ``F = [[∂f/∂x, ∂f/∂θ], [0, Fθ]]`` at the prior estimate (eq. 4–5) and
   ``Φ = e^{FΔt}`` (matrix exponential),
3. propagates ``P⁻ = Φ P⁺ Φᵀ + Qd`` with ``Qd = blockdiag(Q1·Δt, Q2)`` (eq. 6; or the
   Van Loan discretisation), plus optionally the held speed-demand noise mapped through the
   exact zero-order-hold input map Γ (``Γ σ_d² Γᵀ``),
4. forms the residual ``r = y − h(x⁻, θ⁻)`` (eq. 7), ``H = [Cx, Cθ]`` (eq. 8), the gain
   ``K = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹`` (eq. 9), ``z⁺ = z⁻ + K r`` (eq. 10) and the Joseph-form
   ``P⁺ = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ`` (eq. 11).

With ``load_compensation`` α > 0 (soft actuator model) the filter also keeps ℓ, the load
it carries in f_a as a current: after each update ``v = max(0, −f̂_a)``, ℓ drops to v at once
and rises towards it by α per sample. ℓ enters the model as a known input (the fourth entry
of p), so the embedded current limit and anti-windup act on the drive's whole demand
(``SoftActuator``), as the plant's do under a load.

It reports the innovation, its covariance S and the normalised innovation squared
``NIS = rᵀ S⁻¹ r`` at every step. The class is ROS-free; the estimator node wraps it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..models import build_model
from ..models.base import Integrator, StateSpaceModel
from .config import EKFConfig


class RejectedSample(ValueError):
    """A sample the filter refuses (non-finite, wrong size, time not increasing)."""


class FilterOverflow(RejectedSample):
    """Finite but absurd data overflowed the estimate or P: the filter was re-initialised."""


class TimeGap(RejectedSample):
    """A sample more than ``EKFConfig.max_gap`` after the previous one: the filter does not
    predict across it (the caller decides: drop it as an outlier or reset onto it)."""


@dataclass
class StepResult:
    t: float
    z: np.ndarray            # posterior [x; θ]
    sigma: np.ndarray        # sqrt(diag P⁺)
    innovation: np.ndarray   # r = y − ŷ⁻
    S: np.ndarray            # innovation covariance H P⁻ Hᵀ + R
    nis: float               # rᵀ S⁻¹ r
    names: tuple             # names of z (states then θ)
    output_names: tuple
    reset: bool = False      # True when the filter was (re)initialised at this sample
    guard_tripped: bool = False

    def value(self, name: str) -> float:
        return float(self.z[self.names.index(name)])

    def std(self, name: str) -> float:
        return float(self.sigma[self.names.index(name)])


class _Packed:
    """A :class:`StepResult` field of :class:`PackedStepResult` cut from the packed output
    buffer on first access (a view, as the eager result's), then stored on the instance (a
    non-data descriptor: later reads are plain attribute reads, assignment works as usual)."""

    __slots__ = ("name", "k")

    def __init__(self, k: int):
        self.k = k

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        sl, shape = obj._lay[self.k]
        v = obj._o[sl]
        if shape is not None:
            v = v.reshape(shape)
        obj.__dict__[self.name] = v
        return v


class PackedStepResult(StepResult):
    """The compiled path's :class:`StepResult` for a clean sample: ``t``, ``z``, ``nis``, the
    names set, ``sigma``, ``innovation`` and ``S`` views of the step's copy of the packed
    output ``_o`` made when first read (``_lay``: their (slice, shape)); ``reset`` and
    ``guard_tripped`` False. Equal in every field to the eager result; built by
    ``estimation.fast.FastPath.step`` (constructed with the :class:`StepResult` fields, e.g.
    by ``dataclasses.replace``, it is an ordinary one)."""

    sigma = _Packed(0)
    innovation = _Packed(1)
    S = _Packed(2)


class ParameterEKF:
    """EKF parameter estimator for one model and one :class:`EKFConfig`."""

    def __init__(self, config: EKFConfig, model: StateSpaceModel | None = None):
        self.config = config
        self.model = model or build_model(config.model, config.plant)
        m = self.model
        self.nx = m.nx
        self.theta_idx = np.array([m.param_names.index(n) for n in config.estimate], int)
        self.nt = len(self.theta_idx)
        self.n = self.nx + self.nt
        self.names = tuple(m.state_names) + tuple(config.estimate)
        self.output_names = tuple(m.output_names)
        T = config.sample_time
        self.T = T
        # Fθ (continuous) from the per-sample decay fraction: e^{Fθ T} = 1 − d
        self.Ftheta = np.log1p(-np.asarray(config.theta_decay, float)) / T
        # load compensation (EKFConfig.load_compensation): rate α and the slot of f_a in z
        self.ell_alpha = float(config.load_compensation)
        self._ell_j = (self.nx + list(config.estimate).index("f_a")) if self.ell_alpha > 0 else -1
        # config.backend: a compiled path or None (plain); the rotor has its own kernels
        kernel = getattr(self.model, "ekf_kernel", None)
        self._rotor = kernel(self) if kernel is not None else None
        from .fast import attach
        self._fast = attach(self) if kernel is None else None
        self.reset()

    # ---------------------------------------------------------------- lifecycle
    def reset(self) -> None:
        c = self.config
        self.z = np.concatenate([c.x0, c.theta0]).astype(float)
        self.P = np.array(c.P0, float, copy=True)
        self.t = None
        self.u = None
        self.steps = 0
        self._nis_hist = []
        self.ell = 0.0

    @property
    def initialized(self) -> bool:
        return self.t is not None

    # ---------------------------------------------------------------- model glue
    def _p_full(self, theta: np.ndarray) -> np.ndarray:
        if self._ell_j < 0:
            p = np.zeros(self.model.np_)
        else:                                # ℓ, the model's optional known fourth entry
            p = np.zeros(self.model.np_ + 1)
            p[-1] = self.ell
        p[self.theta_idx] = theta
        return p

    def _update_load_compensation(self) -> None:
        """ℓ after an update: ``v = max(0, −f̂_a)``; ℓ = v when v ≤ ℓ (a load's removal is
        followed at once), else ℓ + α·(v − ℓ)."""
        v = -float(self.z[self._ell_j])
        if not v > 0.0:
            v = 0.0
        ell = self.ell
        self.ell = v if v <= ell else ell + self.ell_alpha * (v - ell)

    def _aug_f(self, z, u):
        x, th = z[: self.nx], z[self.nx:]
        dx = self.model.f(x, u, self._p_full(th))
        return np.concatenate([dx, self.Ftheta * th])

    # ---------------------------------------------------------------- steps
    def discretization(self, z: np.ndarray, u: np.ndarray, dt: float):
        """(Φ, Qd) of the augmented model linearised at ``z`` over ``dt`` (eq. 4–6):
        ``F = [[∂f/∂x, ∂f/∂θ], [0, Fθ]]``, ``Φ = e^{FΔt}``, Qd by the configured scheme plus
        the held input noise through Γ. Used by :meth:`predict` (and by the benchmark's
        FilterPy baseline, so both discretise identically)."""
        c = self.config
        m = self.model
        x, th = z[: self.nx], z[self.nx:]
        p = self._p_full(th)
        A, Bp, Bu = m.jacobians(x, u, p)
        n, nx = self.n, self.nx
        F = np.zeros((n, n))
        F[:nx, :nx] = A
        F[:nx, nx:] = Bp[:, self.theta_idx]
        F[nx:, nx:] = np.diag(self.Ftheta)
        Qc = np.zeros((n, n))
        Qc[:nx, :nx] = c.Q1
        # Q2 is a per-sample covariance: intensity Q2/T, contributes Q2·dt/T over dt
        Qc[nx:, nx:] = c.Q2 / self.T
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
                G[:n, n:] = np.vstack([Bu, np.zeros((self.nt, nu))])
                Gamma = expm(G * dt)[:n, n:]
                Qd = Qd + (c.input_noise_std ** 2) * (Gamma @ Gamma.T)
        else:
            Phi = expm(F * dt)
            Qd = Qc * dt
        return Phi, Qd

    def predict(self, u: np.ndarray, dt: float) -> None:
        """Propagate z and P over ``dt`` with the input ``u`` held (eq. 2, 4–6)."""
        if self._fast is not None:
            return self._fast.predict(u, dt)
        c = self.config
        m = self.model
        if hasattr(m, "discretize"):
            return self._predict_discrete(u, dt)
        Phi, Qd = self.discretization(self.z, u, dt)
        steps = max(1, int(math.ceil(c.substeps * dt / self.T - 1e-9)))
        integ = Integrator(c.integrator, steps)
        self.z = integ(_Aug(self), self.z, np.asarray(u, float), None, dt)
        P = Phi @ self.P @ Phi.T + Qd
        self.P = 0.5 * (P + P.T)

    def _discrete_noise(self, u: np.ndarray, dt: float, cache: bool = True) -> np.ndarray:
        """Qd for the discrete-model path (and the UKF): ``Q1·dt`` (euler) or the Van Loan
        integral of Q1 over the state block (van_loan, linearised at the current z; over at
        most one sample time, chained as Q ← ΦQΦᵀ + Q_h over a longer interval), and
        ``Q2·dt/T`` for θ; cached per dt when ``cache`` (LTI models)."""
        c = self.config
        key = round(float(dt), 9)
        store = self.__dict__.setdefault("_qd_cache", {})
        if cache and key in store:
            return store[key]
        n, nx = self.n, self.nx
        Qd = np.zeros((n, n))
        if c.q_discretization == "van_loan":
            x, th = self.z[:nx], self.z[nx:]
            A = self.model.jacobians(x, u, self._p_full(th))[0]
            Mv = np.zeros((2 * nx, 2 * nx))
            Mv[:nx, :nx] = -A
            Mv[:nx, nx:] = c.Q1
            Mv[nx:, nx:] = A.T
            # Van Loan over at most one sample time, chained over longer intervals (a gap of
            # lost samples): e^{−A·dt} of a stiff, damped model (the rotor) overflows the
            # cancellation for dt ≳ 16 samples and Qd came out indefinite (eigenvalues
            # −2.5e-3 at 22 samples, 11 ms). One sample: unchanged.
            k = max(1, int(math.ceil(dt / self.T - 1e-9)))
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
        Qd[nx:, nx:] = c.Q2 * dt / self.T
        if cache:
            if len(store) > 16:
                store.clear()
            store[key] = Qd
        return Qd

    def _predict_discrete(self, u: np.ndarray, dt: float) -> None:
        """Prediction for models with an exact discretisation hook (the rotor): the model's
        ``discretize(dt)`` returns an object with ``step(x, u, p)`` (x at t+dt) and
        ``jacobians(x, u, p) -> (Φ, ∂x⁺/∂p, ∂x⁺/∂u)``. No integrator, no per-step exponential;
        Qd is cached per dt: ``Q1·dt`` (euler) or the Van Loan integral of Q1 over the state
        block (van_loan), and ``Q2·dt/T`` for θ (the x–θ coupling of the noise within one
        step is neglected)."""
        if self._rotor is not None:      # compiled rotor step (config.backend), equal to 1e-9
            return self._rotor.predict(u, dt)
        x, th = self.z[: self.nx], self.z[self.nx:]
        p = self._p_full(th)
        d = self.model.discretize(dt)
        Ad, Bpd, _ = d.jacobians(x, u, p)
        n, nx = self.n, self.nx
        eth = np.exp(self.Ftheta * dt)
        Phi = np.zeros((n, n))
        Phi[:nx, :nx] = Ad
        Phi[:nx, nx:] = Bpd[:, self.theta_idx]
        Phi[nx:, nx:] = np.diag(eth)
        Qd = self._discrete_noise(u, dt)
        self.z = np.concatenate([d.step(x, u, p), eth * th])
        P = Phi @ self.P @ Phi.T + Qd
        self.P = 0.5 * (P + P.T)

    def update(self, y: np.ndarray):
        """Measurement update with the Joseph form (eq. 7–11); returns (r, S, NIS)."""
        if self._fast is not None:
            out = self._fast.update(y)
            if out is not None:
                return out
        if self._rotor is not None:
            return self._rotor.update(y)
        c = self.config
        x, th = self.z[: self.nx], self.z[self.nx:]
        p = self._p_full(th)
        Cx, Cp = self.model.h_jacobians(x, p)
        H = np.hstack([Cx, Cp[:, self.theta_idx]])
        r = y - self.model.h(x, p)
        PHt = self.P @ H.T
        S = H @ PHt + c.R
        S = 0.5 * (S + S.T)
        K = np.linalg.solve(S, PHt.T).T
        self.z = self.z + K @ r
        if c.theta_min is not None:
            self._project()
        IKH = np.eye(self.n) - K @ H
        P = IKH @ self.P @ IKH.T + K @ c.R @ K.T
        self.P = 0.5 * (P + P.T)
        nis = float(r @ np.linalg.solve(S, r))
        return r, S, nis

    def _project(self) -> None:
        """Estimate projection onto the θ bounds, weighted by P⁻¹ (Simon & Chia 2002):
        ``z ← z − P eᵢ (zᵢ − bᵢ)/Pᵢᵢ`` for each violated bound, so correlated components
        (e.g. f_a beside a load held at Q_l ≥ 0) take up what the bound removes; the active
        bound is then a perfect measurement, ``P ← P − P eᵢ eᵢᵀ P / Pᵢᵢ``."""
        c = self.config
        for j in range(self.nt):
            i = self.nx + j
            v = self.z[i]
            b = c.theta_min[j] if v < c.theta_min[j] else (c.theta_max[j] if v > c.theta_max[j] else None)
            if b is None or not self.P[i, i] > 0:
                continue
            Pi = self.P[:, i].copy()
            self.z = self.z - Pi * ((v - b) / Pi[i])
            self.z[i] = b
            # the active bound acts as a perfect measurement θ_j = b_j
            self.P = self.P - np.outer(Pi, Pi) / Pi[i]
            self.P = 0.5 * (self.P + self.P.T)

    def step(self, t: float, y, u) -> StepResult:
        """Process the measurement ``y`` at time ``t`` and store the command ``u`` applied
        from ``t`` on. Predicts with the previous command over the interval, then updates.

        Raises :class:`RejectedSample` (filter untouched) for non-finite or wrongly sized
        data or a time that does not increase, :class:`TimeGap` for a time more than
        ``config.max_gap`` after the previous one, and :class:`FilterOverflow` when finite
        but absurd data (e.g. a command of 1e300) overflows the estimate or P: the filter
        is then re-initialised (it restarts at the next sample) instead of being stuck.
        """
        fast = self._fast
        if fast is not None and not fast._bounded:
            # compiled path (config.backend): same checks, guard and overflow rule inside
            return fast.step(t, y, u)
        res = self._step(t, y, u)
        if not (np.isfinite(res.nis) and np.all(np.isfinite(self.z)) and np.all(np.isfinite(self.P))):
            self.reset()
            raise FilterOverflow("the sample overflows the filter (estimate or covariance not "
                                 "finite: absurd measurement or command): filter re-initialised")
        return res

    def set_input(self, u) -> None:
        """Replace the stored command, the one :meth:`step` applies from the last sample's
        time on (the speed command n_ref is held over the sample, zero-order hold): the
        prediction of the next step integrates with it. The estimate of a sample depends
        only on the commands before it, so a caller that steps with a provisional command
        (the estimator node, when the command of the measurement's stamp has not arrived
        yet) puts the final one here before the next step: ``step(t, y, u_prov)`` then
        ``set_input(u)`` leaves the filter exactly as ``step(t, y, u)``. Checked as the
        command of :meth:`step` (same messages); raises :class:`RejectedSample` with the
        filter untouched. Only ``u`` is replaced (before the first step it is overwritten
        by that step's command). Works for every backend: the compiled paths read the
        stored command at the next step."""
        self.u = self._check("command", u, self.model.nu)

    def _check_gap(self, t) -> None:
        if self.t is not None and self.config.max_gap > 0:
            try:
                gap = float(t) - self.t
            except (TypeError, ValueError):
                raise RejectedSample(f"time stamp {t!r} is not a number") from None
            if gap > self.config.max_gap:
                raise TimeGap(f"time stamp {float(t):.6f} s is {gap:.6g} s after the previous one "
                              f"({self.t:.6f} s), more than max_gap {self.config.max_gap:g} s: "
                              f"not predicted across")

    def _step(self, t: float, y, u) -> StepResult:
        self._check_gap(t)
        if self._fast is not None:  # compiled path (config.backend), same semantics
            res = self._fast.step(t, y, u)
            if res is not None:
                return res
        y = self._check("measurement", y, self.model.ny)
        u = self._check("command", u, self.model.nu)
        if not math.isfinite(t):
            raise RejectedSample(f"time stamp {t!r} is not finite")
        was_reset = False
        if self.t is None:
            was_reset = True
        else:
            dt = t - self.t
            if not dt > 0:
                raise RejectedSample(f"time stamp {t:.6f} s is not after the previous one ({self.t:.6f} s)")
            self.predict(self.u, dt)
        r, S, nis = self.update(y)
        if self._ell_j >= 0:
            self._update_load_compensation()
        self.t = float(t)
        self.u = u
        self.steps += 1
        tripped = self._guard(nis)
        sigma = np.sqrt(np.maximum(np.diag(self.P), 0.0))
        return StepResult(t=float(t), z=self.z.copy(), sigma=sigma, innovation=r, S=S, nis=nis,
                          names=self.names, output_names=self.output_names, reset=was_reset,
                          guard_tripped=tripped)

    def run_arrays(self, t, Y, U):
        """Run a freshly reset filter over arrays (K,), (K, ny), (K, nu) in one compiled loop:
        (Z, SIG, NIS, INN) per sample, equal to :meth:`step` sample by sample, or None when
        that is not possible here (plain backend, bounds, NIS guard, bad or non-finite input,
        time not increasing, a gap above ``max_gap``): then step sample by sample."""
        if self._fast is None:
            return None
        return self._fast.run_arrays(t, Y, U)

    def _guard(self, nis: float) -> bool:
        """Divergence guard: a window of NIS far above its χ² mean resets the filter."""
        c = self.config
        if c.guard_nis <= 0:
            return False
        h = self._nis_hist
        h.append(nis)
        if len(h) > c.guard_window:
            del h[0]
        if len(h) == c.guard_window and (sum(h) / len(h)) > c.guard_nis:
            t, u = self.t, self.u
            self.reset()
            self.t, self.u = t, u
            return True
        return False

    @staticmethod
    def _check(what: str, v, n: int) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RejectedSample(f"{what} is not numeric") from None
        if a.size != n:
            raise RejectedSample(f"{what} has {a.size} values, expected {n}")
        if not np.all(np.isfinite(a)):
            raise RejectedSample(f"{what} contains NaN or inf")
        return a


class _Aug(StateSpaceModel):
    """The augmented dynamics [f(x,u,θ); Fθ θ] seen by the integrator."""

    def __init__(self, ekf: ParameterEKF):
        self._ekf = ekf

    def f(self, z, u, p):
        return self._ekf._aug_f(z, u)


def run_offline(ekf: ParameterEKF, t, Y, U):
    """Run the filter over arrays (K,), (K, ny), (K, nu); returns a list of StepResult."""
    out = []
    for k in range(len(t)):
        out.append(ekf.step(float(t[k]), Y[k], U[k]))
    return out
