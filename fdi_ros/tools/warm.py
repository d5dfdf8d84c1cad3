"""``fdi warm``: compile the numba kernels once, so that no node or tool compiles on its start.

The compiled paths (``backend: auto``/``numba``: the actuator and rotor EKF steps, the
offline whole-stream loop, the complex-model simulator) are compiled by numba on first use
and cached on disk (``__pycache__``, ``cache=True``); on a cold cache the first
``fdi eval`` or node start is silent for tens of seconds while numba compiles. This command
runs each of them on a few samples of a shipped bag, printing one line per kernel before it
starts and its time when done. ``.ci/setup-venv.sh`` runs it after installing; a warm cache
makes it take a few seconds. Without numba it says so and exits 0 (the NumPy paths need no
compilation).
"""
from __future__ import annotations

import dataclasses
import sys
import time

from .common import ArgParser, fail

PROG = "fdi warm"


def _stages():
    """(label, callable) per compiled path, cheapest inputs that reach each kernel."""
    from ..estimation.ekf import ParameterEKF
    from .common import load_estimator, load_rules

    def actuator(preset):
        def go():
            from ..bagio.actuator_bag import read_actuator_bag
            from ..evaluation.runner import measurement_arrays, run
            from ..paramfile import bag_path

            cfg = dataclasses.replace(load_estimator(preset), backend="numba")
            data = read_actuator_bag(bag_path("set3"))
            run(data, cfg, load_rules(f"detector_{preset}"))      # whole-stream loop (fdi eval)
            ekf = ParameterEKF(cfg)                                  # per-sample step (the node)
            t, Y, U = measurement_arrays(data, float(cfg.plant.get("alpha", 0.978)))
            for k in range(5):
                ekf.step(float(t[k]), Y[k], U[k])
        return go

    def rotor():
        cfg = dataclasses.replace(load_estimator("rotor"), backend="numba")
        ekf = ParameterEKF(cfg)
        from ..paramfile import bag_path
        from ..bagio.rotor_bag import read_rotor_bag

        d = read_rotor_bag(bag_path("rotor_measured"))
        for k in range(5):
            ekf.step(float(d.t[k]), d.y[k], d.u[k])

    def simulator():
        from ..sim.actuator_sim import simulate
        from ..sim.scenario import data_set

        simulate([data_set(3, seed=0).with_(duration=0.2)], backend="numba")

    return [("EKF ekf_nl (soft model)", actuator("ekf_nl")),
            ("EKF ekf_l (linear model)", actuator("ekf_l")),
            ("EKF rotor", rotor),
            ("complex-model simulator", simulator)]


def main(argv=None) -> int:
    ap = ArgParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--quiet", action="store_true", help="print only the total")
    a = ap.parse_args(argv)
    try:
        import numba  # noqa: F401
    except ImportError:
        print(f"{PROG}: numba is not installed: nothing to compile (the NumPy paths are used)")
        return 0
    t_all = time.perf_counter()
    if not a.quiet:
        print(f"{PROG}: compiling the numba kernels (cached on disk; a cold cache takes a few "
              f"minutes of CPU, a warm one seconds)", flush=True)
    stages = _stages()
    for i, (label, fn) in enumerate(stages, 1):
        if not a.quiet:
            print(f"  [{i}/{len(stages)}] {label} ...", end="", flush=True)
        t0 = time.perf_counter()
        try:
            fn()
        except Exception as e:   # a stage that cannot run is reported; the others still warm
            if not a.quiet:
                print(" failed")
            return fail(PROG, f"{label}: {type(e).__name__}: {' '.join(str(e).split())}")
        if not a.quiet:
            print(f" {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"{PROG}: numba kernels ready ({time.perf_counter() - t_all:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
