"""How the EKF with Q_l as an estimated parameter splits a step on data from its own model.

Issue 15.3 probe: the soft model (the filter's own model, so no plant mismatch) is simulated
at rest (n_ref = 0) with a current step f_a = +2 A at t = 2 s, and separately with the load
step of the same steady effect, Q_l = −30 N·m (N·Kq = 15 N·m/A); measurement noise σ(n_m) =
``--sigma`` (σ(s_m) scaled alike). The filter is bench/load_state_sweep.config_dict's (Q_l as a
third θ, decays 0) with the given Q2, Q1 on n_m and n_l, input noise, discretisation and
friction width. Printed: f̂_a and −Q̂_l/15 (both in A) 1, 3, 6, 10, 50 and 199 samples after
the step. A filter that used the step's transient would put the current step into f̂_a and the
load step into Q̂_l; docs/CONTINUOUS_DESIGN.md has what it does.

    .venv/bin/python bench/load_state/matched_split.py --sigma 0.03 --q1 0.01 --input-noise 0.001 --qd van_loan
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
import load_state_sweep as L  # noqa: E402

from fdi_ros.estimation.config import EKFConfig  # noqa: E402
from fdi_ros.estimation.ekf import ParameterEKF  # noqa: E402
from fdi_ros.models import build_model  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q2fa", type=float, default=0.16)
    ap.add_argument("--q2ql", type=float, default=25.0)
    ap.add_argument("--sigma", type=float, default=0.3, help="σ(n_m) of the simulated data [rad/s]")
    ap.add_argument("--q1", type=float, default=100.0, help="Q1 on n_m and n_l")
    ap.add_argument("--input-noise", type=float, default=1.0)
    ap.add_argument("--qd", default="euler", choices=("euler", "van_loan"))
    ap.add_argument("--vsmooth", type=float, default=0.5)
    a = ap.parse_args(argv)
    d = L.config_dict(a.q2fa, a.q2ql, 0.0, 0.0, q1nl=a.q1, q1nm=a.q1, vsmooth=a.vsmooth)
    d.update(input_noise_std=a.input_noise, q_discretization=a.qd)
    cfg = EKFConfig.from_dict(d)
    m = build_model("soft", cfg.plant)
    K, k0, sub = 400, 200, 50
    rng = np.random.default_rng(1)
    show = [k0 - 1, k0, k0 + 2, k0 + 5, k0 + 9, k0 + 49, K - 1]
    print(f"Q2 [{a.q2fa:g}, ., {a.q2ql:g}], Q1(n_m, n_l) {a.q1:g}, input noise {a.input_noise:g}, {a.qd}, "
          f"vsmooth {a.vsmooth:g}, sigma(n_m) {a.sigma:g}; samples after the step: -1 1 3 6 10 50 199")
    for label, p in (("f_a = +2 A  ", [2.0, 0, 0, 0]), ("Q_l = -30 N·m", [0, 0, -30.0, 0])):
        x, u, h, Y = np.zeros(6), np.zeros(1), cfg.plant.get("T", 0.01) / sub, []
        for k in range(K):
            pk = np.array(p, float) if k >= k0 else np.zeros(4)
            for _ in range(sub):
                k1 = m.f(x, u, pk)
                k2 = m.f(x + h / 2 * k1, u, pk)
                k3 = m.f(x + h / 2 * k2, u, pk)
                k4 = m.f(x + h * k3, u, pk)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            Y.append([x[2] + a.sigma * rng.standard_normal(),
                      x[4] + 0.002 / 0.978 * (a.sigma / 0.3) * rng.standard_normal()])
        t = np.arange(1, K + 1) * 0.01
        ekf = ParameterEKF(cfg)
        ekf.reset()
        z = ekf.run_arrays(t, np.array(Y), np.zeros((K, 1)))[0]
        ia, il = ekf.names.index("f_a"), ekf.names.index("Q_l")
        print(f"{label}  f̂_a {np.round(z[show, ia], 2)}   −Q̂_l/15 {np.round(-z[show, il] / 15, 2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
