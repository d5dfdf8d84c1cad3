"""Numerical health of the EKF over a long run: P stays symmetric positive definite and bounded.

Feeds ``--steps`` (default 10⁶) samples of noisy closed-form linear-actuator data (exact ZOH
discretisation, square-wave demand with noise; ``test_reliability_core.linear_data``) to the
shipped presets and records, every ``--every`` steps, the smallest and largest eigenvalue of
P, the symmetry error and the largest |z|; prints one line per preset and per decile so
growth would be visible. Exit 1 if P ever stops being SPD or the largest eigenvalue of the
last decile exceeds twice that of the second decile (growth). Run::

    .venv/bin/python bench/numerical_health.py                 # 10^6 steps, ekf_l and ekf_nl
    .venv/bin/python bench/numerical_health.py --steps 20000   # quick
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "test"))


def main(argv=None) -> int:
    from test_reliability_core import _fast_backend, cfg, linear_data

    from fdi_ros.estimation.ekf import ParameterEKF
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--presets", default="ekf_l,ekf_nl")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    t, Y, U = linear_data(a.steps, seed=11)
    print(f"data: {a.steps} steps in {time.perf_counter() - t0:.1f} s")
    rc = 0
    for preset in a.presets.split(","):
        c = cfg(preset, backend=_fast_backend())
        e = ParameterEKF(c)
        dec = max(1, a.steps // 10)
        lo, hi, sym, zmax, nis = math.inf, 0.0, 0.0, 0.0, 0.0
        rows = []
        t1 = time.perf_counter()
        for i in range(a.steps):
            r = e.step(t[i], Y[i], [U[i]])
            nis += r.nis
            if i % a.every == 0:
                P = e.P
                ev = np.linalg.eigvalsh(P)
                lo, hi = min(lo, ev[0]), max(hi, ev[-1])
                sym = max(sym, float(np.abs(P - P.T).max()))
                zmax = max(zmax, float(np.abs(r.z).max()))
            if (i + 1) % dec == 0:
                rows.append((i + 1, lo, hi, sym, zmax, nis / dec))
                lo, hi, sym, zmax, nis = math.inf, 0.0, 0.0, 0.0, 0.0
        wall = time.perf_counter() - t1
        print(f"{preset} (backend {c.backend}): {a.steps} steps in {wall:.1f} s "
              f"({wall / a.steps * 1e6:.1f} us/step)")
        print("  steps     min eig(P)   max eig(P)   max|P-P'|   max|z|     mean NIS")
        for row in rows:
            print("  {:>8d}  {:.3e}    {:.3e}    {:.1e}     {:.3g}    {:.3f}".format(*row))
        spd = all(r[1] > 0 for r in rows)
        grow = len(rows) >= 3 and rows[-1][2] > 2 * rows[1][2]
        print(f"  SPD throughout: {spd}; bounded (last decile max eig <= 2x second): {not grow}")
        if not spd or grow:
            rc = 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
