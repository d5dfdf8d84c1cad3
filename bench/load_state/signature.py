"""Noise-free step signatures of f_a and Q_l in the EKF's own soft model (issue 15.3).

Simulates the soft model (the filter's model, ``config/ekf_nl_shift.yaml`` plant) from rest with
a current step f_a = +1 A and, separately, the load step of the same steady effect,
Q_l = −N·Kq (N·m), and prints n_m and s0 over the first 6 samples: the transient that would let
a filter tell a load from a current fault on the compliant gear.

    .venv/bin/python bench/load_state/signature.py
"""
import numpy as np

from fdi_ros.models import build_model
from fdi_ros.tools.common import load_estimator


def response(model, p, samples=6, dt=0.01, sub=200):
    """n_m [rad/s] and s0 [mrad] at the end of each sample under constant parameters p (RK4)."""
    x, u, h, out = np.zeros(6), np.zeros(1), dt / sub, []
    for _ in range(samples):
        for _ in range(sub):
            k1 = model.f(x, u, p)
            k2 = model.f(x + h / 2 * k1, u, p)
            k3 = model.f(x + h / 2 * k2, u, p)
            k4 = model.f(x + h * k3, u, p)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append((x[2], 1e3 * x[4]))
    return np.array(out)


def main():
    cfg = load_estimator("config/ekf_nl_shift.yaml")
    m = build_model("soft", cfg.plant)
    nk = m.params.N * m.params.Kq
    a = response(m, np.array([1.0, 0.0, 0.0, 0.0]))
    b = response(m, np.array([0.0, 0.0, -nk, 0.0]))
    print(f"N·Kq = {nk:g} N·m/A")
    print("f_a = +1 A          n_m", np.round(a[:, 0], 2), " s0 [mrad]", np.round(a[:, 1], 3))
    print(f"Q_l = {-nk:g} N·m     n_m", np.round(b[:, 0], 2), " s0 [mrad]", np.round(b[:, 1], 3))
    print("difference          n_m", np.round(a[:, 0] - b[:, 0], 2))


if __name__ == "__main__":
    main()
