"""Time simulation of the rotor-bearing system (ROTOR.md): measured, modelled and fault runs.

A :class:`RotorScenario` says which rotor is simulated (the "measured" true rotor, the
"modelled" bad one with 20 % of the unbalance and 1e-6 initial displacements, a bearing-
error variant, or a fault run where the unbalance or a bearing stiffness changes at
``event_time``). :func:`simulate` integrates ``M q̈ + (C + ΩG) q̇ + K q = F(t)`` exactly with
the constant-speed discretisation of :meth:`RotorModel.discretize` at Δt = 1e-4 s (the
rotating unbalance force is integrated exactly over each step), piecewise when the plant
changes; it returns every state at every sample, the true θ, the known input
``u = Ω²[cos Ωt, sin Ωt]`` and noisy or noise-free displacement measurements (noise off by
default, as in the thesis). A bearing fault changes only the bearing springs/dampers; the
modal damping of the healthy rotor is kept (damping does not change with the fault).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..models.rotor import (MEASURED_SETS, RotorMatrices, RotorModel, RotorParams, build_matrices,
                            rotor_input)


@dataclass(frozen=True)
class RotorScenario:
    name: str = "measured"
    duration: float = 1.0             # [s]
    dt: float = 1e-4                  # sample time [s]
    unbalance_fraction: float = 1.0   # θ = fraction · θ(params) before the event
    x0_disp: float = 0.0              # initial displacement on every DOF (m, rad)
    params: dict = field(default_factory=dict)   # RotorParams overrides (e.g. {"k_z": [7e7, 7e7]})
    event_time: float = float("inf")  # [s]
    theta_after: tuple | None = None  # absolute θ after the event
    bearing_after: dict | None = None  # bearing overrides after the event (k_y, k_z, c_y, c_z)
    noise_std: float = 0.0            # displacement sensor noise σ [m]
    seed: int = 0
    reduction: str | None = None      # None (full 88 states) or "guyan"

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.dt)) + 1

    def as_dict(self) -> dict:
        d = asdict(self)
        d["event_time"] = None if not np.isfinite(self.event_time) else self.event_time
        return d


_ME = RotorParams().me
SCENARIOS = {
    "measured": RotorScenario("measured"),
    "modelled": RotorScenario("modelled", unbalance_fraction=0.2, x0_disp=1e-6),
    # thesis variant 4: 30 % error in the vertical bearing stiffness and damping
    "bearing_error": RotorScenario("bearing_error", x0_disp=1e-6,
                                   params={"k_z": [7e7, 7e7], "c_z": [350.0, 350.0]}),
    # a second 2.5 g at r = 63 mm added at 90° at t = 0.5 s: |θ| ×√2, phase 0° → 45°
    "unbalance_change": RotorScenario("unbalance_change", event_time=0.5, theta_after=(_ME, _ME)),
    # bearing at node 10 loses 70 % of its stiffness in both directions at t = 0.5 s
    "bearing_drop": RotorScenario("bearing_drop", event_time=0.5,
                                  bearing_after={"k_y": [5e7, 1.5e7], "k_z": [1e8, 3e7]}),
}


@dataclass
class RotorSimResult:
    scenario: RotorScenario
    t: np.ndarray         # (K,) sample times [s]
    x: np.ndarray         # (K, 2·ndof) states [q; q̇]
    theta: np.ndarray     # (K, 2) true unbalance θ
    u: np.ndarray         # (K, 2) known input Ω²[cos Ωt, sin Ωt]
    dof_names: tuple
    noise: np.ndarray | None = None   # (K, ndof) displacement noise (None = noise-free)

    def disp(self, names) -> np.ndarray:
        """True displacements of the named DOFs, (K, len(names))."""
        idx = [self.dof_names.index(n) for n in names]
        return self.x[:, idx]

    def measure(self, names) -> np.ndarray:
        """Measured displacements (true + noise) of the named DOFs."""
        y = self.disp(names)
        if self.noise is not None:
            y = y + self.noise[:, [self.dof_names.index(n) for n in names]]
        return y


def _bearing_delta(before: RotorParams, after: RotorParams, dof_names):
    n = len(dof_names)
    dK = np.zeros((n, n)); dC = np.zeros((n, n))
    for j, nd in enumerate(before.bearing_nodes):
        iy, iz = dof_names.index(f"n{nd}_y"), dof_names.index(f"n{nd}_z")
        dK[iy, iy] += after.k_y[j] - before.k_y[j]
        dK[iz, iz] += after.k_z[j] - before.k_z[j]
        dC[iy, iy] += after.c_y[j] - before.c_y[j]
        dC[iz, iz] += after.c_z[j] - before.c_z[j]
    return dK, dC


def scenario_model(sc: RotorScenario, measured=None) -> tuple[RotorModel, RotorModel | None]:
    """(model before the event, model after it or None); p carries θ (theta_known = 0)."""
    q = RotorParams.from_dict(sc.params)
    mats = build_matrices(q, sc.reduction)
    m0 = RotorModel(q, measured or MEASURED_SETS[4], sc.reduction, matrices=mats)
    m1 = None
    if sc.bearing_after:
        q1 = RotorParams.from_dict({**sc.params, **sc.bearing_after})
        dK, dC = _bearing_delta(q, q1, mats.dof_names)
        mats1 = RotorMatrices(mats.M, mats.K + dK, mats.C + dC, mats.G, mats.Bf, mats.dof_names,
                              mats.omega_undamped, mats.reduction)
        m1 = RotorModel(q1, m0.output_names, sc.reduction, matrices=mats1)
    return m0, m1


def simulate(sc: RotorScenario | str) -> RotorSimResult:
    """Simulate one scenario (or the name of one in :data:`SCENARIOS`)."""
    if isinstance(sc, str):
        try:
            sc = SCENARIOS[sc]
        except KeyError:
            raise ValueError(f"unknown rotor scenario {sc!r}; choose one of {sorted(SCENARIOS)}") from None
    m0, m1 = scenario_model(sc)
    K = sc.n_samples
    t = np.arange(K) * sc.dt
    u = rotor_input(t, m0.params.rpm)
    th0 = sc.unbalance_fraction * m0.params.theta
    theta = np.tile(th0, (K, 1))
    after = t >= sc.event_time - 1e-12
    if sc.theta_after is not None:
        theta[after] = np.asarray(sc.theta_after, float)
    d0 = m0.discretize(sc.dt)
    d1 = m1.discretize(sc.dt) if m1 is not None else d0
    n = m0.ndof
    x = np.zeros((K, 2 * n))
    x[0, :n] = sc.x0_disp
    # x_{k+1} = Φ x_k + Γ F_k with the plant/θ that act over [t_k, t_{k+1})
    F = np.stack([theta[:, 0] * u[:, 0] - theta[:, 1] * u[:, 1],
                  theta[:, 1] * u[:, 0] + theta[:, 0] * u[:, 1]], axis=-1)
    for k in range(K - 1):
        d = d1 if after[k] else d0
        x[k + 1] = d.Phi @ x[k] + d.Gamma @ F[k]
    noise = None
    if sc.noise_std > 0:
        noise = sc.noise_std * np.random.default_rng(sc.seed).standard_normal((K, n))
    return RotorSimResult(sc, t, x, theta, u, m0.dof_names, noise)
