"""Probe: does the embedded model's missing anti-windup set the current-fault threshold?

Written when the soft model integrated i2 = ∫e also while the current was saturated, while
the complex plant (sets 3, 4) freezes it (anti-windup): after a large reference step into
the limit the filter explained the plant's un-wound integrator with a current bias f_a,
which drove the fault-free f_a/σ maxima that calibration turns into C. Its finding (README,
"Results") led to the shipped soft model's smooth anti-windup (``ActuatorParams.antiwindup``,
in plant and filter); the probe's embedded variant overrides ``f`` completely, so without
``--antiwindup`` it is still the old integrator, now against the anti-windup set-2 plant.

This script embeds a variant of the soft model in the shipped EKF-NL tuning: optionally a
smooth anti-windup (di2 = e·(1 − g), g = logistic((|i_ref| − imax)/0.5 A) ·
logistic(e·sign(i_ref)/1 rad/s)) and optionally a sharper smooth current limit
(i_ref/(1 + |i_ref/imax|^p)^(1/p) instead of imax·tanh(i_ref/imax)), with numerical
Jacobians (plain NumPy path), and prints, per data set, the largest fault-free decision
statistic (the shipped detector template, alarm disabled, as `fdi calibrate` measures it)
over 20 fault-free random variants per set (10 from the calibration seeds 1000+, 10 from
2000+). Usage: python bench/antiwindup_probe.py [--p 4] [--antiwindup]
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros import models as registry
from fdi_ros.detection.calibrate import rules_from_template
from fdi_ros.estimation.config import EKFConfig
from fdi_ros.evaluation.runner import max_statistics, run
from fdi_ros.models.actuator import ActuatorParams, SoftActuator
from fdi_ros.models.base import numerical_jacobians
from fdi_ros.paramfile import config_path, load_params
from fdi_ros.sim.actuator_sim import simulate
from fdi_ros.sim.scenario import data_set, random_variant


def _logistic(v):
    return 0.5 * (1.0 + np.tanh(0.5 * v))


def soft_variant(p_norm: float | None, antiwindup: bool):
    class SoftVariant(SoftActuator):
        def f(self, x, u, p):
            q = self.params
            x, u, p = (np.asarray(a, float) for a in (x, u, p))
            n_f, i2, n_m, n_l, s0, s_l = (x[..., i] for i in range(6))
            e = n_f - n_m
            i_ref = q.Kr * (e + i2 / q.taui) + p[..., 0]
            if p_norm:
                i_m = i_ref / (1.0 + np.abs(i_ref / q.imax) ** p_norm) ** (1.0 / p_norm)
            else:
                i_m = q.imax * np.tanh(i_ref / q.imax)
            di2 = e
            if antiwindup:
                g = _logistic((np.abs(i_ref) - q.imax) / 0.5) * _logistic(e * np.sign(i_ref) / 1.0)
                di2 = e * (1.0 - g)
            Qg = q.kg * (s0 - s_l) + q.dg * (n_m / q.N - n_l)
            dn_m = (q.Kq * i_m - q.bm * n_m - q.Qcm * np.tanh(n_m / q.vsmooth) - Qg / q.N) / q.Jm
            dn_l = (Qg - p[..., 2] - q.Qcl * np.tanh(q.N * n_l / q.vsmooth)) / q.Jl
            return np.stack([(u[..., 0] - n_f) / q.tauf, di2, dn_m, dn_l, n_m / q.N, n_l], axis=-1)

        def jacobians(self, x, u, p):
            return numerical_jacobians(self, x, u, p)

    return SoftVariant


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--p", type=float, default=0.0, help="p-norm current limit (0: tanh, as shipped)")
    ap.add_argument("--antiwindup", action="store_true", help="smooth anti-windup in the embedded model")
    a = ap.parse_args(argv)
    cls = soft_variant(a.p or None, a.antiwindup)
    registry.register("soft_probe", lambda plant=None: cls(ActuatorParams.from_dict(plant)))
    d = dict(load_params(config_path("ekf_nl"), "estimator"), model="soft_probe", backend="numpy")
    cfg = EKFConfig.from_dict(d)
    rules = [replace(r, C=math.inf) for r in
             rules_from_template(load_params(config_path("detector_rules"), "detector"))]
    on = {r.fault: r.on_count for r in rules}
    print(f"embedded model: soft, current limit {'p-norm p=%g' % a.p if a.p else 'tanh'}, "
          f"anti-windup {'smooth' if a.antiwindup else 'none'}")
    for st in (1, 2, 3, 4):
        scs = [random_variant(data_set(st), np.random.default_rng([st, base + i, 7]), name=f"set{st}_{base + i}").fault_free()
               for base in (1000, 2000) for i in range(10)]
        worst = {"actuator_current": (0.0, ""), "position_sensor": (0.0, "")}
        for sim in simulate(scs):
            m = max_statistics(run(sim, cfg, rules), 0.1, on)
            for f, v in m.items():
                if v > worst[f][0]:
                    worst[f] = (v, sim.scenario.name)
        print(f"set {st}: max fault-free statistic: current {worst['actuator_current'][0]:.2f} "
              f"({worst['actuator_current'][1]}), sensor {worst['position_sensor'][0]:.2f} "
              f"({worst['position_sensor'][1]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
