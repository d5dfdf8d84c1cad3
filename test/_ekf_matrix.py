"""Configuration matrix of the actuator EKF for the backend equivalence tests: every option
of :class:`~fdi_ros.estimation.config.EKFConfig` that changes the filter's arithmetic
(model kind, integrator, sub-steps, Q discretisation, held input noise, load compensation,
estimate subset, θ decay, θ bounds, max_gap), built from the shipped presets' YAML."""
from __future__ import annotations

import itertools

import numpy as np

from fdi_ros.estimation.config import EKFConfig
from fdi_ros.paramfile import config_path, load_params

#: θ prior and pseudonoise per estimable parameter (the presets' values; Q_l's are a guess)
_THETA = {"f_a": (1.0e-2, 0.16, 0.02), "f_s": (1.0e-6, 2.5e-5, 0.01), "Q_l": (1.0e-2, 0.04, 0.0)}


def config(model="soft", estimate=("f_a", "f_s"), theta_decay=None, bounds=None, **kw) -> EKFConfig:
    """The shipped preset of ``model`` (soft: ekf_nl, linear: ekf_l) with ``estimate``
    replaced (P0, Q2, theta0, theta_decay resized from :data:`_THETA`) and the keys ``kw``
    set; ``bounds``: (theta_min, theta_max) lists."""
    d = load_params(config_path("ekf_nl" if model == "soft" else "ekf_l"), "estimator")
    nx = len(d["Q1"])
    est = list(estimate)
    d["estimate"] = est
    d["P0"] = list(d["P0"][:nx]) + [_THETA[e][0] for e in est]
    d["Q2"] = [_THETA[e][1] for e in est]
    d["theta0"] = [0.0] * len(est)
    d["theta_decay"] = list(theta_decay) if theta_decay is not None else [_THETA[e][2] for e in est]
    if bounds is not None:
        d["theta_min"], d["theta_max"] = list(bounds[0]), list(bounds[1])
    if "f_a" not in est or model != "soft":
        d["load_compensation"] = 0.0
    d.update(kw)
    return EKFConfig.from_dict(d)


def tolerance(model, kw) -> tuple[float, bool]:
    """(relative tolerance, uniform Δt only) of the numba–NumPy comparison of a configuration.

    1e-9 by default. The soft model's compiled closed forms differ from the NumPy model by
    an ulp or so per evaluation (reciprocals, the exp-form gate: ``actuator_jit``); that is
    all the arithmetic allows where the computation amplifies rounding:

    * Euler sub-steps of the stiff soft model (near its stability limit): 1e-6 (seen
      ≤ 5.4e-8 on the lossy stream of bags/set3, 7 and 20 sub-steps);
    * Van Loan on the soft model: ``e^{M}`` with ``M ∋ −F·Δt``, ‖F·Δt‖ ≈ 20 per sample, is
      cancelled against Φ, so both backends' Qd carry errors of ~1e-16·e^{20·Δt/T}: compared
      on the stream without lost samples at 1e-6 (RK4; seen ≤ 2.4e-7); with the Euler
      integrator or over lost samples the two backends' Qd are not comparable (seen from
      1e-6 to totally different): not in the matrix.
    """
    if model == "soft" and kw.get("q_discretization") == "van_loan":
        return 1e-6, True
    if model == "soft" and kw.get("integrator") == "euler":
        return 1e-6, False
    return 1e-9, False


def matrix():
    """[(id, model, kwargs for :func:`config`)]: the full factorial of integrator × sub-steps
    × q_discretization × input noise (× load compensation for the soft model) with the
    presets' estimate, then one-at-a-time variations of the estimate subset, θ decay, θ
    bounds and max_gap around each preset."""
    out = []
    for model in ("soft", "linear"):
        lcs = (0.0, 0.3) if model == "soft" else (0.0,)
        # sub-steps per 10 ms: the soft model is stiff (one RK4 step diverges within 3 s; see
        # test_overflow_refused_alike), the linear one is not
        nss = (7, 20) if model == "soft" else (1, 4)
        for integ, ns, q, s, lc in itertools.product(("rk4", "euler"), nss, ("euler", "van_loan"),
                                                     (0.0, 1.0), lcs):
            if model == "soft" and integ == "euler" and q == "van_loan":
                continue      # ill-conditioned in both backends: see tolerance()
            out.append((f"{model}-{integ}-ns{ns}-{q}-s{s:g}-lc{lc:g}", model,
                        dict(integrator=integ, substeps=ns, q_discretization=q, input_noise_std=s,
                             load_compensation=lc)))
        for est in (("f_a",), ("f_s",), ("f_a", "f_s", "Q_l"), ("Q_l", "f_a")):
            out.append((f"{model}-est-{'+'.join(est)}", model, dict(estimate=est)))
        out.append((f"{model}-nodecay", model, dict(theta_decay=(0.0, 0.0))))
        out.append((f"{model}-bounds", model, dict(bounds=([-0.05, -np.inf], [1.0, np.inf]))))
        out.append((f"{model}-maxgap0", model, dict(max_gap=0.0)))
    return out
