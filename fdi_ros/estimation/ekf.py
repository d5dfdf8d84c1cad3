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

Layers (docs/ARCHITECTURE.md): :class:`ParameterEKF` does the checks of each sample, the
time handling (Δt, ``max_gap``), the divergence guard, the load compensation ℓ and the
assembly of the :class:`StepResult`, once; the arithmetic of steps 1–4 is a backend's
(:mod:`fdi_ros.estimation.backends`: NumPy, the compiled actuator, the compiled rotor),
picked by ``EKFConfig.backend``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..models import build_model
from ..models.base import StateSpaceModel
from .backends import select
from .backends.base import FilterSpec, out_layout
from .backends.numpy_backend import AugmentedDynamics, NumpyBackend, project
from .config import EKFConfig

_F8 = np.dtype(np.float64)
_ND = np.ndarray
_new = object.__new__
_OVERFLOW_MSG = ("the sample overflows the filter (estimate or covariance not finite: absurd "
                 "measurement or command): filter re-initialised")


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
    :meth:`ParameterEKF.step` for a backend with a fused step (constructed with the
    :class:`StepResult` fields, e.g. by ``dataclasses.replace``, it is an ordinary one)."""

    sigma = _Packed(0)
    innovation = _Packed(1)
    S = _Packed(2)


class ParameterEKF:
    """EKF parameter estimator for one model and one :class:`EKFConfig`.

    ``backend``: a factory ``FilterSpec -> Backend`` replacing the one ``config.backend``
    selects (the UKF passes its own)."""

    def __init__(self, config: EKFConfig, model: StateSpaceModel | None = None, backend=None):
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
        self.spec = FilterSpec(config, m, self.nx, self.nt, self.theta_idx, self.Ftheta, T,
                               self._ell_j >= 0)
        self.backend = backend(self.spec) if backend is not None else select(self.spec)
        b = self.backend
        self._numpy = b if isinstance(b, NumpyBackend) else (getattr(b, "_numpy", None)
                                                            or NumpyBackend(self.spec))
        # the per-step hot path: the backend's fused step and its output buffer
        self._fused = getattr(b, "step", None)
        self._yshape, self._ushape = (m.ny,), (m.nu,)
        sz, ss, sr, sS, self._i_nis, self._i_flag, size = out_layout(self.n, m.ny)
        self._out = np.zeros(size)
        self._slices = (sz, ss, sr, sS)
        self._S_shape = (m.ny, m.ny)
        # PackedStepResult's lazy fields (sigma, innovation, S): (slice, shape) of the output
        self._lay = ((ss, None), (sr, None), (sS, self._S_shape))
        self._max_gap = config.max_gap if config.max_gap > 0 else math.inf
        self._guard_on = config.guard_nis > 0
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
        """The model's parameter vector p for θ (and the current ℓ)."""
        return self.spec.p_full(theta, self.ell)

    def _update_load_compensation(self) -> None:
        """ℓ after an update: ``v = max(0, −f̂_a)``; ℓ = v when v ≤ ℓ (a load's removal is
        followed at once), else ℓ + α·(v − ℓ)."""
        v = -float(self.z[self._ell_j])
        if not v > 0.0:
            v = 0.0
        ell = self.ell
        self.ell = v if v <= ell else ell + self.ell_alpha * (v - ell)

    def _aug_f(self, z, u):
        return AugmentedDynamics(self.spec, self.ell).f(z, u)

    def _discrete_noise(self, u: np.ndarray, dt: float, cache: bool = True) -> np.ndarray:
        """Qd of the discrete-model path (the rotor, the UKF) linearised at the current z
        (:meth:`.backends.numpy_backend.NumpyBackend.discrete_noise`)."""
        return self._numpy.discrete_noise(self.z, u, dt, cache, self.ell)

    # ---------------------------------------------------------------- steps
    def predict(self, u: np.ndarray, dt: float) -> None:
        """Propagate z and P over ``dt`` with the input ``u`` held (eq. 2, 4–6)."""
        self.z, self.P = self.backend.predict(self.z, self.P, u, dt, self.ell)

    def update(self, y: np.ndarray):
        """Measurement update with the Joseph form (eq. 7–11); returns (r, S, NIS)."""
        self.z, self.P, r, S, nis = self.backend.update(self.z, self.P, y, self.ell)
        return r, S, nis

    def _project(self) -> None:
        """Projection of the estimate onto the θ bounds (:func:`.backends.numpy_backend.project`)."""
        self.z, self.P = project(self.spec, self.z, self.P)

    def step(self, t: float, y, u) -> StepResult:
        """Process the measurement ``y`` at time ``t`` and store the command ``u`` applied
        from ``t`` on. Predicts with the previous command over the interval, then updates.

        Raises :class:`RejectedSample` (filter untouched) for non-finite or wrongly sized
        data or a time that does not increase, :class:`TimeGap` for a time more than
        ``config.max_gap`` after the previous one, and :class:`FilterOverflow` when finite
        but absurd data (e.g. a command of 1e300) overflows the estimate or P: the filter
        is then re-initialised (it restarts at the next sample) instead of being stuck.

        The usual sample (a filter already started, ``t`` a Python float with
        ``0 < t − t_prev ≤ max_gap``, y and u float64 vectors of the model's sizes) takes the
        backend's fused step when it has one, with few Python operations, and returns a
        :class:`PackedStepResult`; anything else, a refused or non-finite result and the NIS
        guard go through :meth:`_step_checked` and :meth:`_finish`."""
        fused = self._fused
        tp = self.t
        if (fused is None or tp is None or type(t) is not float or type(y) is not _ND
                or type(u) is not _ND or y.dtype is not _F8 or u.dtype is not _F8
                or y.shape != self._yshape or u.shape != self._ushape):
            return self._step_checked(t, y, u)
        dt = t - tp
        if not (0.0 < dt < math.inf and dt <= self._max_gap):
            return self._step_checked(t, y, u)
        out = self._out
        nis = fused(self.z, self.P, self.u, u, y, dt, True, self.ell, out)
        if nis != nis or self._guard_on:          # not finite, input refused, or a guard
            return self._finish(t, y, u, False, None, None, float(out[self._i_nis]))
        if self._ell_j >= 0:
            self._update_load_compensation()
        o = out.copy()
        self.t = t
        self.u = u
        self.steps += 1
        r = _new(PackedStepResult)
        r.t = t
        r.z = o[:self.n]
        r.nis = nis
        r.names = self.names
        r.output_names = self.output_names
        r._o = o
        r._lay = self._lay
        return r

    def _step_checked(self, t, y, u) -> StepResult:
        """:meth:`step` for any input, every check in the plain order (gap, measurement,
        command, time finite, time increasing). With a fused step, float64 vectors of the
        right sizes are not checked here: the kernel checks their finiteness before it
        touches anything, and a refusal is turned into the same error."""
        self._check_gap(t)
        fused = self._fused
        if (fused is None or type(y) is not _ND or type(u) is not _ND or y.shape != self._yshape
                or u.shape != self._ushape or y.dtype != _F8 or u.dtype != _F8):
            y = self._check("measurement", y, self.model.ny)
            u = self._check("command", u, self.model.nu)
        tp = self.t
        try:
            tf = float(t)
        except (TypeError, ValueError):
            self._check_inputs(y, u)
            raise RejectedSample(f"time stamp {t!r} is not a number") from None
        if not math.isfinite(tf):
            self._check_inputs(y, u)
            raise RejectedSample(f"time stamp {t!r} is not finite")
        dt = 1.0
        if tp is not None:
            dt = tf - tp
            if not dt > 0:
                self._check_inputs(y, u)
                raise RejectedSample(f"time stamp {t:.6f} s is not after the previous one ({tp:.6f} s)")
        if fused is not None:
            out = self._out
            fused(self.z, self.P, self.u if tp is not None else u, u, y, dt, tp is not None,
                  self.ell, out)
            return self._finish(tf, y, u, tp is None, None, None, float(out[self._i_nis]))
        if tp is not None:
            self.predict(self.u, dt)
        r, S, nis = self.update(y)
        return self._finish(tf, y, u, tp is None, r, S, nis)

    def _check_inputs(self, y, u) -> None:
        self._check("measurement", y, self.model.ny)
        self._check("command", u, self.model.nu)

    def _finish(self, tf, y, u, was_reset, r, S, nis) -> StepResult:
        """The rest of a step after the backend ran: the refusal of a non-finite input (the
        fused kernel's flag −1), the load compensation, time and command bookkeeping, the
        NIS guard, the overflow rule (z, P and NIS finite, else re-initialise and raise
        :class:`FilterOverflow`) and the :class:`StepResult`. ``r is None``: the outputs are
        in the fused step's buffer."""
        out = self._out if r is None else None
        if out is not None and out[self._i_flag] == -1.0:
            self._check_inputs(y, u)              # raises: y or u is not finite
            raise AssertionError("the kernel refused a finite sample")  # pragma: no cover
        if self._ell_j >= 0:
            self._update_load_compensation()
        self.t = tf
        self.u = u
        self.steps += 1
        tripped = self._guard(nis)
        if tripped:
            ok = math.isfinite(nis)
        elif out is not None:
            ok = out[self._i_flag] == 1.0
        else:
            ok = math.isfinite(nis) and bool(np.all(np.isfinite(self.z))) and bool(np.all(np.isfinite(self.P)))
        if not ok:
            self.reset()
            raise FilterOverflow(_OVERFLOW_MSG)
        if out is not None:
            o = out.copy()
            sz, ss, sr, sS = self._slices
            r, S = o[sr], o[sS].reshape(self._S_shape)
            z, sigma = (o[sz], o[ss]) if not tripped else (None, None)
        if out is None or tripped:
            z = self.z.copy()
            sigma = np.sqrt(np.maximum(np.diag(self.P), 0.0))
        return StepResult(tf, z, sigma, r, S, nis, self.names, self.output_names, was_reset, tripped)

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
        by that step's command). Works for every backend: they read the stored command at
        the next step."""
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

    def run_arrays(self, t, Y, U):
        """Run a freshly reset filter over arrays (K,), (K, ny), (K, nu) in one compiled loop:
        (Z, SIG, NIS, INN) per sample, equal to :meth:`step` sample by sample, or None when
        that is not possible here (a backend without a stream loop, NIS guard, bad or
        non-finite input, time not increasing, a gap above ``max_gap``, a result that is
        not finite): then step sample by sample. The filter state afterwards is that of the
        last step."""
        run = getattr(self.backend, "run", None)
        c = self.config
        m = self.model
        if run is None or c.guard_nis > 0 or self.t is not None:
            return None
        t = np.ascontiguousarray(t, float)
        Y = np.ascontiguousarray(Y, float)
        U = np.ascontiguousarray(U, float)
        K = t.shape[0]
        if (K == 0 or t.ndim != 1 or Y.shape != (K, m.ny) or U.shape != (K, m.nu)
                or not (np.all(np.isfinite(t)) and np.all(np.isfinite(Y)) and np.all(np.isfinite(U)))):
            return None
        d = np.diff(t)
        if d.size and (not np.all(d > 0) or (c.max_gap > 0 and d.max() > c.max_gap)):
            return None
        z0, P0 = self.z.copy(), self.P.copy()
        got = run(t, Y, U, self.z, self.P)
        if got is None:
            self.z, self.P = z0, P0
            return None
        Z, SIG, NIS, INN, self.ell = got
        self.t = float(t[-1])
        self.u = U[-1].copy()
        self.steps += K
        return Z, SIG, NIS, INN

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


class _Aug(AugmentedDynamics):
    """The augmented dynamics [f(x,u,θ); Fθ θ] of a filter (with its current ℓ), seen by an
    integrator (the benchmark's FilterPy baseline)."""

    def __init__(self, ekf: ParameterEKF):
        self._ekf = ekf

    def f(self, z, u, p=None):
        return self._ekf._aug_f(z, u)


def run_offline(ekf: ParameterEKF, t, Y, U):
    """Run the filter over arrays (K,), (K, ny), (K, nu); returns a list of StepResult."""
    out = []
    for k in range(len(t)):
        out.append(ekf.step(float(t[k]), Y[k], U[k]))
    return out
