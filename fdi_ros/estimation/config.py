"""Estimator configuration: every tuning value of the EKF parameter estimator, validated.

An :class:`EKFConfig` is built from the ``ros__parameters`` of an estimator YAML (see
``config/``) or from a plain dict. Validation happens here, once, and every error names the
parameter and says what is wrong, so a node can refuse to start with a one-line message.

Units and conventions (seed p. 483): ``Q1`` is the state noise *intensity* (the seed's
``diag(...)/Δt`` values), ``Q2`` the parameter pseudonoise covariance *per sample* (1σ per
step ≈ 0.2 × the largest fault), ``R`` the measurement covariance of ``[n_m, s_m/α]``,
``P0`` the initial covariance of ``z = [x; θ]``, ``theta_decay`` the fraction by which each
θ estimate shrinks per sample without driving terms (Fθ = ln(1 − d)/T).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..models import build_model, model_kinds
from ..params import ESTIMATOR, PLANT_ACTUATOR, ParamError
from ..params import by_name as schema_by_name
from ..params import check as _check
from ..params import names as schema_names


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


_E = schema_by_name(ESTIMATOR)


def _checked(p, v, name=None):
    """``v`` checked against the schema entry ``p`` (fdi_ros.params); ConfigError naming it."""
    try:
        return _check(p, v, name)
    except ParamError as e:
        raise ConfigError(str(e)) from None


def _get(name: str, d: dict):
    """``d[name]`` or its schema default, checked."""
    p = _E[name]
    return _checked(p, d.get(name, p.default))


def _matrix(name: str, v, n: int, *, psd: bool = True, pd: bool = False) -> np.ndarray:
    """Accept a scalar (× I), a diagonal list of n, or a full row-major list of n²."""
    if isinstance(v, bool) or v is None:
        raise ConfigError(f"{name}: expected a number, a list of {n} or of {n * n} numbers, got {v!r}")
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected numbers, got {v!r}") from None
    if a.ndim == 0:
        m = float(a) * np.eye(n)
    elif a.ndim == 1 and a.size == n:
        m = np.diag(a)
    elif a.ndim == 1 and a.size == n * n:
        m = a.reshape(n, n)
    elif a.ndim == 2 and a.shape == (n, n):
        m = a
    else:
        raise ConfigError(f"{name}: expected a scalar, {n} diagonal values or {n * n} row-major "
                          f"values, got {a.size} values")
    if not np.all(np.isfinite(m)):
        raise ConfigError(f"{name}: values must be finite")
    if not np.allclose(m, m.T, rtol=1e-12, atol=1e-15):
        raise ConfigError(f"{name}: matrix must be symmetric")
    if psd or pd:
        ev = np.linalg.eigvalsh(m) if n else np.array([])
        if pd and ev.size and ev.min() <= 0:
            raise ConfigError(f"{name}: matrix must be positive definite (smallest eigenvalue {ev.min():.3g})")
        if ev.size and ev.min() < -1e-12 * max(1.0, abs(ev).max()):
            raise ConfigError(f"{name}: matrix must be positive semi-definite (smallest eigenvalue {ev.min():.3g})")
    return m


def _vector(name: str, v, n: int) -> np.ndarray:
    if isinstance(v, bool):
        raise ConfigError(f"{name}: expected numbers, got {v!r}")
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected numbers, got {v!r}") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ConfigError(f"{name}: expected {n} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: values must be finite")
    return a


@dataclass
class EKFConfig:
    """Validated tuning of one EKF parameter estimator (see module docstring for units)."""

    preset: str
    model: str
    estimate: tuple            # θ names, a subset of the model's exogenous parameters
    Q1: np.ndarray             # state noise intensity (nx × nx)
    Q2: np.ndarray             # parameter pseudonoise covariance per sample (nθ × nθ)
    R: np.ndarray              # measurement covariance (ny × ny)
    P0: np.ndarray             # initial covariance of z = [x; θ]
    x0: np.ndarray
    theta0: np.ndarray
    theta_decay: np.ndarray    # per-sample decay fraction of each θ (seed: 0.02, 0.01)
    sample_time: float = 0.01  # nominal Δt [s]; sub-steps scale with the actual interval
    integrator: str = "rk4"
    substeps: int = 20
    #: held speed-demand noise σ [rad/s] mapped through the exact ZOH input map (0 = off)
    input_noise_std: float = 0.0
    #: "euler": Qd = Q·Δt (seed eq. 6); "van_loan": exact for the linearised model
    q_discretization: str = "euler"
    #: physical parameters passed to the model factory (for the actuator: ActuatorParams)
    plant: dict = field(default_factory=dict)
    #: NIS divergence guard: mean NIS over ``guard_window`` samples above this → reset (0 = off)
    guard_nis: float = 0.0
    guard_window: int = 50
    #: longest interval [s] the filter predicts across; a later sample raises
    #: :class:`~fdi_ros.estimation.ekf.TimeGap` (a stamp far in the future must not make the
    #: filter integrate over hours, or freeze it for minutes). 0 = no limit
    max_gap: float = 1.0
    #: bounds on θ (estimate projection after each update, e.g. a passive load Q_l >= 0)
    theta_min: np.ndarray | None = None
    theta_max: np.ndarray | None = None
    #: "numpy" (plain path), "numba" (compiled fast path, fdi_ros.estimation.fast) or "auto"
    backend: str = "numpy"
    #: load compensation rate α in [0, 1] (0 = off; soft model with f_a estimated): the load the
    #: filter carries in f_a moves its current limit and anti-windup (ParameterEKF)
    load_compensation: float = 0.0

    @property
    def nx(self) -> int:
        return self.Q1.shape[0]

    @property
    def ntheta(self) -> int:
        return len(self.estimate)

    # ------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict) -> "EKFConfig":
        d = _unflatten(dict(d))
        unknown = sorted(set(d) - schema_names(ESTIMATOR))
        if unknown:
            raise ConfigError(f"unknown estimator parameter(s) {unknown}")
        model_kind = d.get("model")
        kinds = [k for k in model_kinds() if k != "complex"]  # complex: simulation only
        if model_kind not in kinds:
            raise ConfigError(f"model: must be one of {kinds}, got {model_kind!r}")
        plant = d.get("plant") or {}
        if not isinstance(plant, dict):
            raise ConfigError(f"plant: expected a map of physical parameters, got {plant!r}")
        _check_plant_signs(model_kind, plant)
        if model_kind in ("linear", "soft"):      # the actuator's ActuatorParams: ranges
            known_plant = schema_by_name(PLANT_ACTUATOR)
            for k, v in plant.items():
                if k in known_plant:
                    _checked(known_plant[k], v, f"plant.{k}")
        try:
            model = build_model(model_kind, plant)
        except (ValueError, TypeError) as e:
            raise ConfigError(f"plant: {e}") from None
        est = d.get("estimate", ["f_a", "f_s"])
        if isinstance(est, str) or not all(isinstance(s, str) for s in est):
            raise ConfigError(f"estimate: expected a list of names, got {est!r}")
        bad = [s for s in est if s not in model.param_names]
        if bad or len(set(est)) != len(est):
            raise ConfigError(f"estimate: names must be distinct, from {list(model.param_names)}; got {list(est)}")
        nx, nt, ny = model.nx, len(est), model.ny
        for req in ("Q1", "Q2", "R", "P0"):
            if req not in d:
                raise ConfigError(f"{req}: missing (required)")
        T = d.get("sample_time", getattr(getattr(model, "params", None), "T", None))
        T = _checked(_E["sample_time"], T)
        sub = _get("substeps", d)
        integ = _get("integrator", d)
        qd = _get("q_discretization", d)
        decay = _vector("theta_decay", d.get("theta_decay", 0.0), nt)
        if np.any(decay < 0) or np.any(decay >= 1):
            raise ConfigError(f"theta_decay: each value must be in [0, 1), got {decay.tolist()}")
        ins = _get("input_noise_std", d)
        gn = _get("guard_nis", d)
        gw = _get("guard_window", d)
        mg = _get("max_gap", d)
        bounds = {}
        for key, default in (("theta_min", -np.inf), ("theta_max", np.inf)):
            v = d.get(key)
            if v is None:
                bounds[key] = np.full(nt, default)
                continue
            try:
                a = np.array([default if x is None else x for x in (v if isinstance(v, (list, tuple)) else [v] * nt)], float)
            except (TypeError, ValueError):
                raise ConfigError(f"{key}: expected {nt} numbers (null for unbounded), got {v!r}") from None
            if a.shape != (nt,) or np.any(np.isnan(a)):
                raise ConfigError(f"{key}: expected {nt} numbers (null for unbounded), got {v!r}")
            bounds[key] = a
        if np.any(bounds["theta_min"] > bounds["theta_max"]):
            raise ConfigError("theta_min: must not exceed theta_max")
        backend = _get("backend", d)
        if backend == "numba":
            from ..models.actuator_jit import available
            if not available():
                raise ConfigError("backend: 'numba' requested but numba is not installed "
                                  "(pip install numba, extra 'fast'); use 'numpy' or 'auto'")
            if model_kind not in ("linear", "soft", "rotor"):
                raise ConfigError(f"backend: no compiled path for model {model_kind!r} "
                                  "(only 'linear', 'soft' and 'rotor'); use 'numpy' or 'auto'")
        lc = _get("load_compensation", d)
        if lc > 0 and (model_kind != "soft" or "f_a" not in est):
            raise ConfigError(f"load_compensation: needs model 'soft' with 'f_a' in estimate "
                              f"(it moves the soft model's current limit by the load carried in "
                              f"f_a); model {model_kind!r}, estimate {list(est)}")
        return cls(
            load_compensation=float(lc),
            theta_min=bounds["theta_min"],
            theta_max=bounds["theta_max"],
            preset=str(d.get("preset", model_kind)),
            model=model_kind,
            estimate=tuple(est),
            Q1=_matrix("Q1", d["Q1"], nx),
            Q2=_matrix("Q2", d["Q2"], nt),
            R=_matrix("R", d["R"], ny, pd=True),
            P0=_matrix("P0", d["P0"], nx + nt, pd=True),
            x0=_vector("x0", d.get("x0", 0.0), nx),
            theta0=_vector("theta0", d.get("theta0", 0.0), nt),
            theta_decay=decay,
            sample_time=float(T),
            integrator=integ,
            substeps=int(sub),
            input_noise_std=float(ins),
            q_discretization=qd,
            plant=dict(plant),
            guard_nis=float(gn),
            guard_window=int(gw),
            max_gap=float(mg),
            backend=str(backend),
        )


#: actuator plant parameters (models.actuator.ActuatorParams) that are divisors, gains, time
#: constants or limits: 0 or a negative value divides by zero or turns a sign around (α = 0:
#: the estimator divides the position by α; α < 0 inverts the sensor), so they must be > 0
_ACTUATOR_POSITIVE = ("T", "alpha", "N", "Kq", "Jm", "Jl", "Kr", "taui", "Tip", "imax", "nmax",
                      "tauf", "kg", "vsmooth")


def _check_plant_signs(model_kind: str, plant: dict) -> None:
    """Refuse an actuator ``plant.<name>`` of _ACTUATOR_POSITIVE that is not > 0."""
    if model_kind not in ("linear", "soft", "complex"):
        return
    for k in _ACTUATOR_POSITIVE:
        v = plant.get(k)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and not v > 0:
            raise ConfigError(f"plant.{k}: must be > 0, got {v!r}")


def _unflatten(d: dict) -> dict:
    """ROS flattens nested YAML maps to dotted names (``plant.Kq``); accept both forms."""
    out: dict = {}
    for k, v in d.items():
        if "." in k:
            head, tail = k.split(".", 1)
            out.setdefault(head, {})
            if not isinstance(out[head], dict):
                raise ConfigError(f"{head}: cannot be both a value and a map")
            out[head][tail] = v
        else:
            if isinstance(v, dict) and isinstance(out.get(k), dict):
                out[k].update(v)
            else:
                out[k] = v
    return out
