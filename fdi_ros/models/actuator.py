"""The industrial actuator benchmark: parameters and the linear, soft and complex models.

An electro-mechanical position servo (seed eq. 12 state order ``[n_f, i2, n_m, n_l, s0,
s_l]``): an analog PI velocity loop drives a motor through a current limit; a compliant
gear (ratio N, stiffness kg, damping dg) moves a load with friction and an unknown load
torque Q_l. Exogenous parameters ``p = [f_a, f_s, Q_l]``: the current (drive) fault f_a [A],
the position-sensor fault f_s [rad] and the unknown load torque Q_l [N·m]. Known input
``u = [n_ref]``: the speed command (plus, in the simulator, the speed-demand noise v_d).
Measurements ``y = [n_m, s_m/α]`` with ``s_m = α·s0 + f_s``: the estimator divides the
position by the known scale factor α, as the seed does (so ∂y/∂f_s = 1/α).

Three models (ACTUATOR.md): ``LinearActuator`` (3 states, rigid gear, EKF-L),
``SoftActuator`` (6 states, tanh saturation and friction, differentiable, EKF-NL) and
``ComplexActuator`` (hard current limit with anti-windup, backlash, stiction, Coulomb
friction, end stops; simulation only). The parameter values are this project's
reconstruction, not the original benchmark's table.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from .base import StateSpaceModel


@dataclass(frozen=True)
class ActuatorParams:
    """Physical parameters (ACTUATOR.md table; SI units, motor speeds rad/s)."""

    T: float = 0.01          # sample time [s]
    alpha: float = 0.978     # position sensor scale factor
    N: float = 50.0          # gear ratio motor : output
    Kq: float = 0.30         # torque constant [N·m/A]
    Jm: float = 2.0e-4       # motor + gear input inertia [kg·m²]
    Jl: float = 0.10         # load inertia at output [kg·m²]
    bm: float = 1.0e-4       # motor viscous friction [N·m·s/rad]
    Kr: float = 0.10         # velocity PI gain [A/(rad/s)]
    taui: float = 0.030      # velocity PI integral time [s]
    Kp: float = 800.0        # position PI gain [(rad/s)/rad]
    Tip: float = 0.5         # position PI integral time [s]
    imax: float = 10.0       # current limit [A]
    nmax: float = 300.0      # speed command limit [rad/s]
    tauf: float = 0.005      # speed reference filter time constant [s]
    kg: float = 1.2e4        # gear stiffness, output side [N·m/rad]
    dg: float = 6.0          # gear damping, output side [N·m·s/rad]
    beta: float = 1.0e-3     # backlash half width [rad] (complex model)
    Qcm: float = 0.03        # motor Coulomb friction [N·m]
    Qsm: float = 0.05        # motor stiction [N·m] (complex model)
    Qcl: float = 2.0         # load Coulomb friction [N·m]
    Qsl: float = 3.0         # load stiction [N·m] (complex model)
    smax: float = 0.5        # load end stops [rad] (complex model)
    vsmooth: float = 0.5     # tanh friction smoothing width, motor-side speed [rad/s]
    antiwindup: float = 1.0  # soft model: 1 = smooth anti-windup of i2, 0 = none
    aw_di: float = 0.5       # soft anti-windup: width of the current gate around imax [A]
    aw_de: float = 1.0       # soft anti-windup: width of the speed-error gate [rad/s]
    limit_width: float = 0.0  # soft current limit: 0 = imax·tanh(i/imax); > 0 = clip with rounded corners of this half width [A]

    def with_(self, **kw) -> "ActuatorParams":
        return replace(self, **kw)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "ActuatorParams":
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown actuator parameter(s) {unknown}; known: {sorted(known)}")
        for k, v in d.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                raise ValueError(f"actuator parameter {k!r} must be a finite number, got {v!r}")
        for k in ("aw_di", "aw_de"):
            if k in d and d[k] <= 0:
                raise ValueError(f"actuator parameter {k!r} is a gate width and must be > 0, got {d[k]!r}")
        if "limit_width" in d and d["limit_width"] < 0:
            raise ValueError(f"actuator parameter 'limit_width' is the soft current limit's width "
                             f"(0 = tanh) and must be >= 0, got {d['limit_width']!r}")
        if "antiwindup" in d and not 0.0 <= d["antiwindup"] <= 1.0:
            raise ValueError(f"actuator parameter 'antiwindup' must lie in [0, 1] (1 = on), got {d['antiwindup']!r}")
        return cls(**{k: float(v) for k, v in d.items()})


PARAM_NAMES = ("f_a", "f_s", "Q_l")
OUTPUT_NAMES = ("n_m", "s0")  # the second output is s_m/α = s0 + f_s/α


class _ActuatorBase(StateSpaceModel):
    input_names = ("n_ref",)
    param_names = PARAM_NAMES
    output_names = OUTPUT_NAMES

    def __init__(self, params: ActuatorParams | None = None):
        self.params = params or ActuatorParams()
        self._i_nm = self.state_names.index("n_m")
        self._i_s0 = self.state_names.index("s0")

    def h(self, x, p):
        x = np.asarray(x, float)
        p = np.asarray(p, float)
        return np.stack([x[..., self._i_nm], x[..., self._i_s0] + p[..., 1] / self.params.alpha], axis=-1)

    def h_jacobians(self, x, p):
        Cx = np.zeros((2, self.nx))
        Cx[0, self._i_nm] = 1.0
        Cx[1, self._i_s0] = 1.0
        Cp = np.zeros((2, self.np_))
        Cp[1, 1] = 1.0 / self.params.alpha
        return Cx, Cp


class LinearActuator(_ActuatorBase):
    """Linear 3-state model ``[i2, n_m, s0]``: rigid gear, ``J = Jm + Jl/N²``, no friction but bm.

    ``e = n_ref − n_m``; ``i_m = Kr·(e + i2/taui) + f_a``; ``di2 = e``;
    ``J·dn_m = Kq·i_m − bm·n_m − Q_l/N``; ``ds0 = n_m/N``. Linear in x, u and p, so a load
    Q_l is exactly a current fault of ``−Q_l/(N·Kq)`` (the seed's central observation).
    """

    state_names = ("i2", "n_m", "s0")

    def __init__(self, params: ActuatorParams | None = None):
        super().__init__(params)
        q = self.params
        J = q.Jm + q.Jl / q.N**2
        self.J = J
        self.rigid_load_factor = q.N * q.Kq   # −Q_l/(N·Kq) is exactly an f_a (docstring)
        A = np.array([
            [0.0, -1.0, 0.0],
            [q.Kq * q.Kr / (q.taui * J), (-q.Kq * q.Kr - q.bm) / J, 0.0],
            [0.0, 1.0 / q.N, 0.0],
        ])
        Bu = np.array([[1.0], [q.Kq * q.Kr / J], [0.0]])
        Bp = np.array([[0.0, 0.0, 0.0], [q.Kq / J, 0.0, -1.0 / (q.N * J)], [0.0, 0.0, 0.0]])
        self.A, self.Bu, self.Bp = A, Bu, Bp

    def f(self, x, u, p):
        x = np.asarray(x, float)
        return x @ self.A.T + np.asarray(u, float) @ self.Bu.T + np.asarray(p, float) @ self.Bp.T

    def jacobians(self, x, u, p):
        return self.A, self.Bp, self.Bu


def _logistic(v):
    return 0.5 * (1.0 + np.tanh(0.5 * v))


def current_limit(q: ActuatorParams, i):
    """The soft model's current limit ``i_m(i)`` and its slope ``di_m/di``: ``imax·tanh(i/imax)``
    (``limit_width = 0``, ACTUATOR.md's soft model) or a clip with rounded corners of half
    width ``w = limit_width`` (a drive's current limiter): ``i_m = i`` for ``|i| ≤ imax − w``,
    ``±imax`` for ``|i| ≥ imax + w``, and in between, with ``s = (|i| − imax + w)/(2w)``,
    ``|i_m| = imax − w + 2w·(s − s³ + s⁴/2)``, whose slope ``1 − 3s² + 2s³`` falls smoothly
    from 1 to 0 (i_m is twice continuously differentiable; no transcendental function)."""
    i = np.asarray(i, float)
    w = q.limit_width
    if w <= 0.0:
        t = np.tanh(i / q.imax)
        return q.imax * t, 1.0 - t * t
    a = np.abs(i)
    s = (a - (q.imax - w)) / (2.0 * w)
    band = (q.imax - w) + (2.0 * w) * (s - s * s * s + 0.5 * s * s * s * s)
    mag = np.where(s <= 0.0, a, np.where(s >= 1.0, q.imax, band))
    slope = np.where(s <= 0.0, 1.0, np.where(s >= 1.0, 0.0, 1.0 - 3.0 * s * s + 2.0 * s * s * s))
    return np.copysign(mag, i), slope


def _aw_gate(q: ActuatorParams, i_ref, e):
    """The soft model's anti-windup gate ``g`` and its partials ``∂g/∂i_ref``, ``∂g/∂e``.

    ``g = aw·[L(a₊)·L(b) + L(a₋)·(1 − L(b))]``, ``a± = (±i_ref − imax)/aw_di``,
    ``b = e/aw_de``: near 1 while the current demand is beyond the limit and the speed error
    pushes it further, near 0 otherwise; smooth everywhere, so the EKF's Jacobian exists.
    """
    ap = (i_ref - q.imax) / q.aw_di
    an = (-i_ref - q.imax) / q.aw_di
    Lp, Ln, Le = _logistic(ap), _logistic(an), _logistic(e / q.aw_de)
    g = q.antiwindup * (Lp * Le + Ln * (1.0 - Le))
    g_i = q.antiwindup * (Lp * (1.0 - Lp) * Le - Ln * (1.0 - Ln) * (1.0 - Le)) / q.aw_di
    g_e = q.antiwindup * (Lp - Ln) * Le * (1.0 - Le) / q.aw_de
    return g, g_i, g_e


class SoftActuator(_ActuatorBase):
    """Soft nonlinear 6-state model ``[n_f, i2, n_m, n_l, s0, s_l]`` (differentiable).

    ``dn_f = (n_ref − n_f)/tauf``; ``e = n_f − n_m``; ``i_ref = Kr·(e + i2/taui) + f_a``;
    ``i_m = imax·tanh(i_ref/imax)``; ``di2 = e·(1 − g)`` with the smooth anti-windup gate
    ``g = aw·[L((i_ref − imax)/aw_di)·L(e/aw_de) + L((−i_ref − imax)/aw_di)·L(−e/aw_de)]``,
    ``L`` the logistic function: the integrator is frozen (g → 1) while the demand exceeds
    the limit and the error drives it further, as the complex model's hard anti-windup does
    (ACTUATOR.md's common equations), and runs freely otherwise (``antiwindup = 0``: no gate);
    ``Qg = kg·(s0 − s_l) + dg·(n_m/N − n_l)``;
    ``Jm·dn_m = Kq·i_m − bm·n_m − Qcm·tanh(n_m/v) − Qg/N``;
    ``Jl·dn_l = Qg − Q_l − Qcl·tanh(N·n_l/v)``; ``ds0 = n_m/N``; ``ds_l = n_l``.
    The load friction's slope at standstill, Qcl·N/v = 200 N·m·s/rad, makes the model stiff.

    The limit's shape is ``current_limit`` (``limit_width``). An optional fourth entry of p,
    ℓ ≥ 0 (the *load compensation* of an estimator that carries the load in f_a, set by
    :class:`~fdi_ros.estimation.ekf.ParameterEKF`, a known input: not differentiated), moves
    the limit to where the plant's is: ``i_m = lim(i_ref + ℓ) − ℓ`` and the anti-windup gate
    on ``i_ref + ℓ``. Outside the limit it changes nothing; the simulator never sets it.
    """

    state_names = ("n_f", "i2", "n_m", "n_l", "s0", "s_l")

    def f(self, x, u, p):
        q = self.params
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        p = np.asarray(p, float)
        n_f, i2, n_m, n_l, s0, s_l = (x[..., i] for i in range(6))
        e = n_f - n_m
        ell = p[..., 3] if p.shape[-1] > 3 else 0.0
        i_ref = q.Kr * (e + i2 / q.taui) + p[..., 0] + ell
        i_m = current_limit(q, i_ref)[0] - ell
        g = _aw_gate(q, i_ref, e)[0]
        Qg = q.kg * (s0 - s_l) + q.dg * (n_m / q.N - n_l)
        dn_m = (q.Kq * i_m - q.bm * n_m - q.Qcm * np.tanh(n_m / q.vsmooth) - Qg / q.N) / q.Jm
        dn_l = (Qg - p[..., 2] - q.Qcl * np.tanh(q.N * n_l / q.vsmooth)) / q.Jl
        return np.stack([(u[..., 0] - n_f) / q.tauf, e * (1.0 - g), dn_m, dn_l, n_m / q.N, n_l],
                        axis=-1)

    def jacobians(self, x, u, p):
        q = self.params
        n_f, i2, n_m, n_l, s0, s_l = (float(v) for v in x)
        e = n_f - n_m
        ell = float(p[3]) if len(p) > 3 else 0.0
        i_ref = q.Kr * (e + i2 / q.taui) + float(p[0]) + ell
        sech2_i = float(current_limit(q, i_ref)[1])            # d i_m / d i_ref
        sech2_m = 1.0 - np.tanh(n_m / q.vsmooth) ** 2
        sech2_l = 1.0 - np.tanh(q.N * n_l / q.vsmooth) ** 2
        a = q.Kq * sech2_i * q.Kr / q.Jm                        # d(dn_m)/d e
        A = np.zeros((6, 6))
        A[0, 0] = -1.0 / q.tauf
        # di2 = e·(1 − g(i_ref, e)): total derivative in e (directly and through i_ref)
        g, g_i, g_e = _aw_gate(q, i_ref, e)
        d_e = (1.0 - g) - e * (g_e + g_i * q.Kr)
        A[1, 0], A[1, 2] = d_e, -d_e
        A[1, 1] = -e * g_i * q.Kr / q.taui
        # dn_m row
        A[2, 0] = a
        A[2, 1] = a / q.taui
        A[2, 2] = -a - (q.bm + q.Qcm * sech2_m / q.vsmooth + q.dg / q.N**2) / q.Jm
        A[2, 3] = q.dg / (q.N * q.Jm)
        A[2, 4] = -q.kg / (q.N * q.Jm)
        A[2, 5] = q.kg / (q.N * q.Jm)
        # dn_l row
        A[3, 2] = q.dg / (q.N * q.Jl)
        A[3, 3] = (-q.dg - q.Qcl * q.N * sech2_l / q.vsmooth) / q.Jl
        A[3, 4] = q.kg / q.Jl
        A[3, 5] = -q.kg / q.Jl
        A[4, 2] = 1.0 / q.N
        A[5, 3] = 1.0
        Bp = np.zeros((6, 3))
        Bp[1, 0] = -e * g_i
        Bp[2, 0] = q.Kq * sech2_i / q.Jm
        Bp[3, 2] = -1.0 / q.Jl
        Bu = np.zeros((6, 1))
        Bu[0, 0] = 1.0 / q.tauf
        return A, Bp, Bu


class ComplexActuator(_ActuatorBase):
    """Complex nonlinear model (simulation only): the soft model's structure with hard effects.

    Hard current limit ``sat(i_ref, ±imax)`` with anti-windup (the integrator is frozen
    while saturated in the direction of e), gear backlash (dead zone of half width beta),
    stiction and Coulomb friction on motor and load (Karnopp stick band), end stops
    ``|s_l| ≤ smax`` (stiff spring-damper). Integrated by :meth:`step` with a small fixed
    step (semi-implicit Euler), not by the smooth integrators; ``f`` gives the slip-phase
    derivative for reference only.
    """

    state_names = ("n_f", "i2", "n_m", "n_l", "s0", "s_l")
    smooth = False
    #: stick band [rad/s motor-side] and end-stop spring/damper
    v_stick: float = 1e-3
    k_stop: float = 1e6
    d_stop: float = 2e3

    def _torques(self, x, p):
        q = self.params
        n_f, i2, n_m, n_l, s0, s_l = (x[..., i] for i in range(6))
        e = n_f - n_m
        i_ref = q.Kr * (e + i2 / q.taui) + p[..., 0]
        i_m = np.clip(i_ref, -q.imax, q.imax)
        sat = ((i_ref > q.imax) & (e > 0)) | ((i_ref < -q.imax) & (e < 0))
        d = s0 - s_l
        bl = np.where(d > q.beta, d - q.beta, np.where(d < -q.beta, d + q.beta, 0.0))
        engaged = bl != 0.0
        Qg = q.kg * bl + np.where(engaged, q.dg * (n_m / q.N - n_l), 0.0)
        over = np.abs(s_l) - q.smax
        Qstop = np.where(over > 0, np.sign(s_l) * (self.k_stop * over) + self.d_stop * n_l, 0.0)
        return e, i_m, sat, Qg, Qstop

    @staticmethod
    def _friction(v, drive, Qc, Qs, band):
        """Karnopp friction: in the stick band it cancels the drive torque up to Qs."""
        stick = np.abs(v) < band
        return np.where(stick, np.clip(drive, -Qs, Qs), Qc * np.sign(v))

    def f(self, x, u, p):
        q = self.params
        x = np.asarray(x, float)
        u = np.asarray(u, float)
        p = np.asarray(p, float)
        e, i_m, sat, Qg, Qstop = self._torques(x, p)
        n_f, n_m, n_l = x[..., 0], x[..., 2], x[..., 3]
        drive_m = q.Kq * i_m - q.bm * n_m - Qg / q.N
        drive_l = Qg - p[..., 2] - Qstop
        Fm = self._friction(n_m, drive_m, q.Qcm, q.Qsm, self.v_stick)
        Fl = self._friction(q.N * n_l, drive_l, q.Qcl, q.Qsl, self.v_stick)
        return np.stack([(u[..., 0] - n_f) / q.tauf, np.where(sat, 0.0, e),
                         (drive_m - Fm) / q.Jm, (drive_l - Fl) / q.Jl, n_m / q.N, n_l], axis=-1)

    def step(self, x, u, p, h: float):
        """One semi-implicit Euler step of length h; velocities crossing zero under
        friction are caught and held in the stick band (no chattering)."""
        q = self.params
        dx = self.f(x, u, p)
        x = np.array(x, float, copy=True)
        n_m_old, n_l_old = x[..., 2].copy(), x[..., 3].copy()
        x[..., 0] += h * dx[..., 0]
        x[..., 1] += h * dx[..., 1]
        n_m = n_m_old + h * dx[..., 2]
        n_l = n_l_old + h * dx[..., 3]
        # friction may not reverse a velocity by itself: a sign change means it stopped
        n_m = np.where((n_m * n_m_old < 0) & (np.abs(n_m_old) >= self.v_stick), 0.0, n_m)
        n_l = np.where((n_l * n_l_old < 0) & (np.abs(q.N * n_l_old) >= self.v_stick), 0.0, n_l)
        x[..., 2], x[..., 3] = n_m, n_l
        x[..., 4] += h * n_m / q.N
        x[..., 5] += h * n_l
        return x

    def jacobians(self, x, u, p):  # pragma: no cover - the EKF never embeds this model
        from .base import numerical_jacobians
        return numerical_jacobians(self, x, u, p)


MODELS = {"linear": LinearActuator, "soft": SoftActuator, "complex": ComplexActuator}


def make_model(kind: str, params: ActuatorParams | None = None) -> StateSpaceModel:
    try:
        return MODELS[kind](params)
    except KeyError:
        raise ValueError(f"unknown actuator model {kind!r}; choose one of {sorted(MODELS)}") from None
