"""Which soft-model parameters identification estimates, which it cannot, and why.

The soft model (:class:`fdi_ros.models.actuator.SoftActuator`) seen through the recorded
speed command n_ref, the motor speed n_m and the position s_m has two exact symmetries, so
two parameters are *structurally* unidentifiable from such data whatever the motion:

- **torque scale**: multiplying the motor constant Kq, both inertias Jm, Jl, the gear
  stiffness kg and damping dg, the frictions bm, Qcm, Qcl and the load Q_l by one factor
  leaves every speed and position unchanged (every torque balance is divided by an
  inertia). Kq is held at its prior (the motor's data sheet); the torque parameters are
  then estimated *relative to that Kq* (scale them all by Kq_true/Kq_prior if Kq is wrong).
  The monitor is unaffected: f_a enters as a current, and the current's scale is Kr's.
- **current scale**: multiplying the velocity-PI gain Kr and the current limit imax by one
  factor and every torque parameter by the same factor (Kq held) leaves the data unchanged
  too. imax (the drive's current limit, a setting) is held at its prior; Kr is then
  identified, from the motion that reaches the limit. Data that never saturate leave Kr
  confounded with the torque parameters: the Jacobian's SVD shows it and Kr is kept at
  its prior.

The other parameters are identifiable in principle; whether *these data* determine them
is measured (confidence intervals, SVD of the Jacobian) by :mod:`.fit`.
"""
from __future__ import annotations

#: estimated by default (all enter the model multiplicatively; fitted as log(p / prior))
FREE = ("Jm", "Jl", "kg", "dg", "bm", "Qcm", "Qcl", "Kr", "taui", "tauf")

#: held at their prior because no speed/position data can tell them (see module docstring)
STRUCTURAL = {
    "Kq": "torque scale: Kq, Jm, Jl, kg, dg, bm, Qcm, Qcl scaled together leave n_m, s_m "
          "unchanged; held at prior, torque parameters are relative to it",
    "imax": "current scale: Kr and imax (and the torque parameters) scaled together leave "
            "n_m, s_m unchanged; held at prior (the drive's current limit setting)",
}

#: what each parameter is, for the report
MEANING = {
    "Jm": "motor + gear input inertia [kg·m²]", "Jl": "load inertia [kg·m²]",
    "kg": "gear stiffness [N·m/rad]", "dg": "gear damping [N·m·s/rad]",
    "bm": "motor viscous friction [N·m·s/rad]", "Qcm": "motor Coulomb friction [N·m]",
    "Qcl": "load Coulomb friction [N·m]", "Kr": "velocity PI gain [A/(rad/s)]",
    "taui": "velocity PI integral time [s]", "tauf": "speed reference filter time constant [s]",
    "Kq": "motor torque constant [N·m/A]", "imax": "current limit [A]",
    "sigma_n": "speed sensor noise σ_n [rad/s]", "sigma_s": "position sensor noise σ_s [rad]",
    "sigma_d": "speed-demand noise σ_d [rad/s]",
}

NOISE = ("sigma_n", "sigma_s", "sigma_d")


def check_free(names) -> tuple:
    from ..models.actuator import ActuatorParams
    known = set(ActuatorParams().as_dict())
    names = tuple(names)
    bad = [n for n in names if n not in FREE and n not in STRUCTURAL]
    if bad:
        hint = [n for n in bad if n in known]
        why = (f"{hint} are known actuator parameters but not estimated (fixed structure or "
               f"settings)" if hint else "unknown names")
        raise ValueError(f"free parameters {bad}: {why}; choose from {list(FREE)}")
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"free parameters must be distinct and non-empty, got {list(names)}")
    return names
