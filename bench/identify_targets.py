"""What keeps the worked example from its monitoring targets: estimator × calibration data.

Runs the detector template (config/detector_rules.yaml), calibrated by
:func:`fdi_ros.detection.calibrate.calibrate_parallel`, on the example's faulty bags with
estimators that differ in their plant and noise levels — the identified YAML, and the
example's true parameters (the soft model of ``fdi_ros.identification.example``'s plant,
Coulomb friction only) with the true noise — each calibrated on two data sets: the shipped
``cal_*`` bags, and N fault-free set-3 and N set-4 duty cycles of the same actuator
(seeds 3130 up, not shipped). It prints per estimator and calibration the current
threshold C and, for ``fault_set3`` and ``fault_set4``, the current and sensor delay and
false-alarm samples. It uses the example's ground truth, which a user does not have: it
explains the results in docs/IDENTIFY.md and is not a step of the user's path.

    python bench/identify_targets.py --estimator my_actuator.yaml [--second DIR] [--all]

``--second DIR``: the second actuator's bags (``python -m fdi_ros.identification.example
DIR second``) and its plant. ``--all`` adds true parameters with the identified noise and
identified parameters with the true noise.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from fdi_ros.bagio.actuator_bag import read_actuator_bag  # noqa: E402
from fdi_ros.detection.calibrate import calibrate_parallel, rules_from_template  # noqa: E402
from fdi_ros.estimation.config import EKFConfig  # noqa: E402
from fdi_ros.evaluation.runner import run, score  # noqa: E402
from fdi_ros.identification import example  # noqa: E402
from fdi_ros.paramfile import config_path, load_params  # noqa: E402
from fdi_ros.sim.actuator_sim import simulate  # noqa: E402
from fdi_ros.sim.scenario import data_set  # noqa: E402

TRUE_NOISE = (0.3, 0.002, 1.0)


def estimator(ident: dict, plant: dict | None, noise) -> EKFConfig:
    d = {k: v for k, v in ident.items() if not k.startswith("plant.")}
    pl = {k[6:]: v for k, v in ident.items() if k.startswith("plant.")}
    if plant is not None:
        pl = {**dict(plant), "limit_width": pl.get("limit_width", 0.5)}
    d["plant"] = pl
    if noise is not None:
        sn, ss, sd = noise
        alpha = float(pl.get("alpha", 0.978))
        d["R"] = [sn ** 2, (ss / alpha) ** 2]
        d["input_noise_std"] = sd
    return EKFConfig.from_dict(d)


def cell(sc: dict, fault: str) -> str:
    v = sc[fault]
    d = v.get("delay")
    return f"{'missed' if d is None else f'{d:.2f} s'}, {v.get('false_alarm_samples')} FA"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", required=True, help="the identified estimator YAML")
    ap.add_argument("--second", help="directory of the second actuator's bags")
    ap.add_argument("--cycles", type=int, default=20, help="duty cycles per set (default 20)")
    ap.add_argument("--all", action="store_true", help="also the mixed plant/noise estimators")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    where = a.second or os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bags",
                                     "example_actuator")
    P = example.SECOND_PLANT if a.second else example.EXAMPLE_PLANT
    true = {k: getattr(P, k) for k in ("Jm", "Jl", "kg", "dg", "bm", "Qcm", "Qcl", "Kq", "Kr",
                                       "taui", "tauf", "imax")}
    ident = load_params(a.estimator, "estimator")
    rules = rules_from_template(load_params(config_path("detector_rules"), "detector"))
    cal = [read_actuator_bag(p) for p in sorted(glob.glob(os.path.join(where, "cal_*")))]
    faults = [read_actuator_bag(os.path.join(where, f"fault_set{s}")) for s in (3, 4)]
    scs = [data_set(s, seed=3100 + 10 * s + k).fault_free().with_(name=f"cycle_set{s}_{k}")
           for s in (3, 4) for k in range(a.cycles)]
    cycles = simulate(scs, P)
    variants = [("identified / identified", None, None), ("true / true", true, TRUE_NOISE)]
    if a.all:
        variants += [("true / identified", true, None), ("identified / true", None, TRUE_NOISE)]
    print(f"| estimator plant / noise | calibration | C current | set 3 current | set 4 current "
          f"| set 3 sensor | set 4 sensor |\n|---|---|---|---|---|---|---|")
    for name, plant, noise in variants:
        cfg = estimator(ident, plant, noise)
        for cname, data in ((f"{len(cal)} cal bags", cal), (f"{2 * a.cycles} cycles", cycles)):
            cal_rules, _ = calibrate_parallel(cfg, rules, data, jobs=a.jobs)
            C = {r.fault: r.C for r in cal_rules}
            sc = [score(run(d, cfg, cal_rules), d.fault_windows()) for d in faults]
            print(f"| {name} | {cname} | {C['actuator_current']:.3g} | "
                  f"{cell(sc[0], 'actuator_current')} | {cell(sc[1], 'actuator_current')} | "
                  f"{cell(sc[0], 'position_sensor')} | {cell(sc[1], 'position_sensor')} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
