"""Two-hypothesis filter bank on the onset transient: EKF[f_a, f_s] vs EKF[Q_l, f_s].

The research probe behind the README's "same-sign cases" paragraph: both filters embed the
soft model with the shipped tuned EKF-NL settings; the second estimates the load Q_l instead
of the current bias, with the same pseudonoise in current-equivalent units
(σ_Q = σ_fa·N·Kq per sample). At each sample it prints the log-likelihood ratio
ln p(r | EKF[f_a]) − ln p(r | EKF[Q_l]) and its sum over the last 3 samples around the load
onset (1.2 s), the load removal (2.3 s) and the current fault (2.7 s). Positive favours the
current-fault hypothesis.

    .venv/bin/python bench/filter_bank_llr.py set2 set3 set4
"""
import dataclasses
import sys

import numpy as np

from fdi_ros.bagio.actuator_bag import read_actuator_bag
from fdi_ros.estimation.ekf import ParameterEKF
from fdi_ros.evaluation.runner import measurement_arrays
from fdi_ros.paramfile import bag_path
from fdi_ros.tools.common import load_estimator


def main(bags):
    a_cfg = load_estimator("ekf_nl")
    q = 0.30 * 50.0  # N·Kq: N·m at the output per A of motor current
    b_cfg = dataclasses.replace(
        a_cfg, estimate=("Q_l", "f_s"),
        Q2=np.diag([a_cfg.Q2[0, 0] * q * q, a_cfg.Q2[1, 1]]),
        P0=np.diag(np.concatenate([np.diag(a_cfg.P0)[:6], [a_cfg.P0[6, 6] * q * q, a_cfg.P0[7, 7]]])),
        backend="numpy")
    for b in bags:
        d = read_actuator_bag(bag_path(b))
        t, Y, U = measurement_arrays(d, 0.978)
        A, B = ParameterEKF(a_cfg), ParameterEKF(b_cfg)
        ra = [A.step(t[k], Y[k], U[k]) for k in range(len(t))]
        rb = [B.step(t[k], Y[k], U[k]) for k in range(len(t))]
        ll = lambda r: -0.5 * (r.nis + np.log(np.linalg.det(r.S)))  # noqa: E731
        llr = np.array([ll(x) - ll(y) for x, y in zip(ra, rb)])
        print(b)
        for name, t0 in (("load onset", 1.2), ("load removal", 2.3), ("current fault", 2.7)):
            k = int(round(t0 / 0.01))
            print(f"  {name:<14} t={t0:.2f}: LLR per sample {np.round(llr[k + 1:k + 4], 1).tolist()}, "
                  f"sum of 3 = {llr[k + 1:k + 4].sum():+.1f}; NIS EKF[f_a] {ra[k + 1].nis:.1f}, "
                  f"EKF[Q_l] {rb[k + 1].nis:.1f}")


if __name__ == "__main__":
    main(sys.argv[1:] or ["set2", "set3", "set4"])
