"""Benchmark: identification time of 2 minutes of 100 Hz data (issue 18's target ≤ 60 s).

Runs :func:`fdi_ros.identification.fit.identify` on the four 30 s identification
recordings of the worked example (``bags/example_actuator/ident_*``, 12 000 samples) with
the default options and prints the wall-clock and the process CPU time, the predictor runs
and the time per run, and the machine's load average (the machine is shared: wall time
under load is not the code's). The first call compiles the predictor (numba, cached on
disk) and is timed separately. ``--json FILE`` writes the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", nargs="*", default=[f"bags/example_actuator/ident_{i}" for i in range(1, 5)])
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    import numpy as np

    from fdi_ros.identification import predictor as pr
    from fdi_ros.identification.data import load_recordings
    from fdi_ros.identification.fit import Options, identify
    from fdi_ros.tools.common import load_estimator
    from fdi_ros.models.actuator import ActuatorParams
    cfg = load_estimator("ekf_nl")
    prior = ActuatorParams.from_dict(cfg.plant)
    segs = load_recordings(a.bags, prior.alpha)
    n = sum(len(s.u) for s in segs)
    t0 = time.perf_counter()
    s = segs[0]
    K = len(s.u)
    pr.predict_errors(pr.packed(prior), s.T, 10, s.y, s.u, 0.09, 4e-6, 1.0, np.full(6, 1e-6), 1.0,
                      np.eye(7), np.zeros((K, 2)), np.zeros((K, 3)), np.zeros((K, 7)))
    compile_s = time.perf_counter() - t0
    load0 = os.getloadavg()[0]
    w0, c0 = time.perf_counter(), time.process_time()
    res = identify(segs, prior, Options())
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    out = {"samples": n, "seconds_of_data": round(n * segs[0].T, 1), "wall_s": round(wall, 2),
           "cpu_s": round(cpu, 2), "predictor_runs": res.nfev,
           "ms_per_run_cpu": round(1000 * cpu / max(res.nfev, 1), 1), "compile_or_cache_load_s": round(compile_s, 2),
           "cores": os.cpu_count(), "load_average_before": round(load0, 2),
           "load_average_after": round(os.getloadavg()[0], 2),
           "identified": [p.name for p in res.params if p.status == "identified"],
           "held": [p.name for p in res.params if p.status != "identified"]}
    print(f"identification of {n} samples ({out['seconds_of_data']} s at {1 / segs[0].T:g} Hz): "
          f"wall {wall:.1f} s, CPU {cpu:.1f} s on {out['cores']} cores, {res.nfev} predictor runs "
          f"({out['ms_per_run_cpu']} ms CPU each); load average {load0:.1f} → "
          f"{out['load_average_after']:.1f}; target ≤ 60 s wall: {'met' if wall <= 60 else 'NOT met'}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
