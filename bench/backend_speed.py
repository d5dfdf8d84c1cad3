"""Speed of the estimator backends: steps per second of ``ParameterEKF.step`` and samples per
second of the whole-stream run (``ParameterEKF.run_arrays``).

Cases: EKF-NL and EKF-L (shipped presets) on bags/set3 (repeated ten times) with the compiled actuator backend
(per step and whole stream) and the NumPy backend (per step), and the shipped rotor preset
on bags/rotor_bearing_drop (compiled rotor backend and NumPy, per step). Each figure is the
best of ``--repeat`` timed passes after one warm-up pass (the compiled kernels loaded).

    python bench/backend_speed.py [--repeat 5] [--json FILE]

To compare two trees, run it once per tree (``PYTHONPATH=<other tree> python
bench/backend_speed.py``) and divide the figures; ``--label`` names the tree in the output.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np


def _best(fn, repeat: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    ap.add_argument("--label", default="")
    ap.add_argument("--only", default="", help="run only the cases whose name contains this")
    a = ap.parse_args(argv)

    import fdi_ros
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.estimation.ekf import ParameterEKF
    from fdi_ros.evaluation.runner import measurement_arrays
    from fdi_ros.paramfile import bag_path, config_path, load_params
    from fdi_ros.tools.common import load_estimator

    t0, Y0, U0 = measurement_arrays(read_actuator_bag(bag_path("set3")), 0.978)
    reps = 10                      # set3 repeated: 3000 samples at its median Δt
    t = np.arange(reps * len(t0)) * float(np.median(np.diff(t0)))
    Y, U = np.tile(Y0, (reps, 1)), np.tile(U0, (reps, 1))
    tl = [float(x) for x in t]
    res = {"tree": a.label or fdi_ros.__file__}
    key = [""]

    def per_step(cfg, tt, YY, UU, n=None):
        if a.only and a.only not in key[0]:
            return None
        e = ParameterEKF(cfg)
        n = len(tt) if n is None else n

        def go():
            e.reset()
            step = e.step
            for k in range(n):
                step(tt[k], YY[k], UU[k])
        return n / _best(go, a.repeat)

    def stream(cfg):
        if a.only and a.only not in key[0]:
            return None
        e = ParameterEKF(cfg)

        def go():
            e.reset()
            assert e.run_arrays(t, Y, U) is not None
        return len(t) / _best(go, a.repeat)

    for p in ("ekf_nl", "ekf_l"):
        cfg = load_estimator(p)
        fast = dataclasses.replace(cfg, backend="numba")
        key[0] = f"{p}_numba_step_per_s"
        res[key[0]] = per_step(fast, tl, Y, U)
        key[0] = f"{p}_numba_stream_per_s"
        res[key[0]] = stream(fast)
        key[0] = f"{p}_numpy_step_per_s"
        res[key[0]] = per_step(dataclasses.replace(cfg, backend="numpy"), tl, Y, U,
                               100 if p == "ekf_nl" else 300)
    d = read_rotor_bag(bag_path("rotor_bearing_drop"))
    rd = load_params(config_path("rotor"), "estimator")
    rt = [float(x) for x in d.t]
    for be in ("numba", "numpy"):
        cfg = EKFConfig.from_dict({**rd, "backend": be})
        key[0] = f"rotor_{be}_step_per_s"
        res[key[0]] = per_step(cfg, rt, d.y, d.u, 1000 if be == "numba" else 300)
    res = {k: v for k, v in res.items() if v is not None}
    w = max(len(k) for k in res)
    for k, v in res.items():
        print(f"{k:<{w}}  {v:,.0f}" if isinstance(v, float) else f"{k:<{w}}  {v}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
