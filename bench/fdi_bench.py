"""``fdi bench``: the performance figures of docs/PERFORMANCE.md, each printed by a benchmark.

Estimator throughput (in-process, one core: the tool re-executes itself with
``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=1``): samples/s of EKF-L, EKF-NL (shipped presets:
RK4, 20 and 4 sub-steps), the rotor EKF and UKF over a long synthetic stream (the shipped
bags looped end to end, time continued), each run side by side in the same process with the
baseline — the same models, Jacobians and discretisation driven by FilterPy's
``ExtendedKalmanFilter`` / ``UnscentedKalmanFilter`` — and with our plain NumPy path,
repeated, reported as min/median of ours/baseline; the baseline's estimates are checked
against ours. The ROS pipeline (replay → estimator → detector as separate processes:
lossless replay rate, latency, ten namespaced pairs, memory) lives in
``bench/pipeline_bench.py``; ``fleet`` (the ``fleet`` node's CPU per actuator-sample at
N = 1, 8, 32, 100 actuators, lossless, beside the single-actuator ``pair``) in
``bench/fleet.py``; the Monte-Carlo wall time runs ``fdi eval --monte-carlo``. ``--json FILE`` writes every figure; ``--quick`` uses tiny sizes (the
smoke test); ``--only NAME…`` selects benchmarks.

Lives in the source tree's ``bench/``, not in the installed package: run it as
``fdi bench …`` (the thin entry point ``fdi_ros.tools.bench`` finds this directory) or
``python bench/fdi_bench.py …``; it needs the bench extras (``pip install -e .[bench]``:
filterpy, numba).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time

sys.path[:0] = [p for p in (os.path.dirname(os.path.abspath(__file__)),
                            os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
                if p not in sys.path]   # pipeline_bench beside this file; fdi_ros of the checkout

PROG = "fdi bench"
ESTIMATORS = ("ekf_l", "ekf_nl", "rotor_ekf", "rotor_ukf")
PIPELINE = ("pipeline_rate", "pipeline_latency", "pipeline_multi", "pipeline_memory")
ALL = ESTIMATORS + PIPELINE + ("fleet", "montecarlo")


def _single_thread_env() -> bool:
    return os.environ.get("OPENBLAS_NUM_THREADS") == "1" and os.environ.get("OMP_NUM_THREADS") == "1"


def machine() -> dict:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy
    import scipy
    info = {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__}
    try:
        import numba
        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None
    try:
        import filterpy
        info["filterpy"] = filterpy.__version__
    except ImportError:
        info["filterpy"] = None
    return info


# ----------------------------------------------------------------------------- streams
def actuator_stream(n_samples: int):
    """(t, Y, U): bags/set1..set4 looped end to end to ``n_samples``, time continued at T."""
    import numpy as np

    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.evaluation.runner import measurement_arrays
    from fdi_ros.paramfile import bag_path
    Ys, Us = [], []
    for s in ("set1", "set2", "set3", "set4"):
        _, Y, U = measurement_arrays(read_actuator_bag(bag_path(s)), 0.978)
        Ys.append(Y)
        Us.append(U)
    Y, U = np.concatenate(Ys), np.concatenate(Us)
    reps = int(math.ceil(n_samples / len(Y)))
    Y, U = np.tile(Y, (reps, 1))[:n_samples], np.tile(U, (reps, 1))[:n_samples]
    t = np.arange(n_samples) * 0.01
    return t, np.ascontiguousarray(Y), np.ascontiguousarray(U)


def rotor_stream(n_samples: int):
    """(t, Y, U): bags/rotor_measured looped to ``n_samples`` (2 kHz), shaft input continued
    (the looped input phase jumps at each join; that is a transient, not an error)."""
    import numpy as np

    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.paramfile import bag_path
    d = read_rotor_bag(bag_path("rotor_measured"))
    reps = int(math.ceil(n_samples / len(d.t)))
    Y = np.tile(d.y, (reps, 1))[:n_samples]
    U = np.tile(d.u, (reps, 1))[:n_samples]
    dt = float(np.median(np.diff(d.t)))
    return np.arange(n_samples) * dt, np.ascontiguousarray(Y), np.ascontiguousarray(U)


# ----------------------------------------------------------------------------- FilterPy baselines
def _plain_discretization(ekf, z, u, dt):
    """(Φ, Qd) exactly as ParameterEKF.predict computes them (scipy expm)."""
    return ekf._numpy.discretization(z, u, dt, ekf.ell)   # the NumPy backend's (eq. 4–6)


def filterpy_ekf_run(cfg, t, Y, U):
    """Our model, Jacobians, integrator and discretisation driven by FilterPy's
    ``ExtendedKalmanFilter``: we set F (=Φ) and Q (=Qd) and integrate x ourselves in
    ``predict_x``; FilterPy does P⁻ = FPFᵀ + Q and the update (its Joseph form).
    Returns the (K, n) estimates."""
    import numpy as np
    from filterpy.kalman import ExtendedKalmanFilter

    from fdi_ros.estimation.ekf import ParameterEKF, _Aug
    from fdi_ros.models.base import Integrator

    ref = ParameterEKF(cfg)       # model glue only (Jacobians, θ mapping); never stepped
    m, n, c = ref.model, ref.n, cfg
    aug = _Aug(ref)
    disc = getattr(m, "discretize", None)

    class _EKF(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = self._next_x

    f = _EKF(dim_x=n, dim_z=m.ny, dim_u=m.nu)
    f.x = np.concatenate([c.x0, c.theta0]).astype(float)
    f.P = np.array(c.P0, float)
    f.R = np.array(c.R, float)
    nx = ref.nx
    x0 = np.zeros(m.nx)
    Cx, Cp = m.h_jacobians(x0, np.zeros(m.np_))

    def HJ(z):
        Cx, Cp = m.h_jacobians(z[:nx], ref._p_full(z[nx:]))
        return np.hstack([Cx, Cp[:, ref.theta_idx]])

    def Hx(z):
        return m.h(z[:nx], ref._p_full(z[nx:]))

    qd_cache = {}
    out = np.empty((len(t), n))
    for k in range(len(t)):
        if k:
            dt = float(t[k] - t[k - 1])
            u = U[k - 1]
            if disc is not None:  # rotor: exact discretisation, Qd cached per dt (as ours)
                d = disc(dt)
                z = f.x
                Ad, Bpd, _ = d.jacobians(z[:nx], u, ref._p_full(z[nx:]))
                eth = np.exp(ref.Ftheta * dt)
                Phi = np.zeros((n, n))
                Phi[:nx, :nx] = Ad
                Phi[:nx, nx:] = Bpd[:, ref.theta_idx]
                Phi[nx:, nx:] = np.diag(eth)
                key = round(dt, 9)
                if key not in qd_cache:
                    ref.z = z.copy()                    # Qd as the filter's (cached per dt)
                    qd_cache[key] = ref._discrete_noise(u, dt)
                Qd = qd_cache[key]
                f._next_x = np.concatenate([d.step(z[:nx], u, ref._p_full(z[nx:])), eth * z[nx:]])
            else:
                Phi, Qd = _plain_discretization(ref, f.x, u, dt)
                steps = max(1, int(math.ceil(c.substeps * dt / ref.T - 1e-9)))
                f._next_x = Integrator(c.integrator, steps)(aug, f.x, np.asarray(u, float), None, dt)
            f.F, f.Q = Phi, Qd
            f.predict()
        f.update(Y[k], HJ, Hx)
        if ref._ell_j >= 0:      # EKF-NL's load compensation, updated as ParameterEKF does
            ref.z = f.x
            ref._update_load_compensation()
        out[k] = f.x
    return out


def filterpy_ukf_run(cfg, t, Y, U, alpha=1.0, beta=2.0, kappa=0.0):
    """The rotor UKF's equations with FilterPy's ``UnscentedKalmanFilter`` (Merwe points,
    the same α, β, κ and Qd; the model's exact discrete step as fx)."""
    import numpy as np
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from fdi_ros.estimation.ekf import ParameterEKF

    ref = ParameterEKF(cfg)
    m, n, nx, c = ref.model, ref.n, ref.nx, cfg
    pts = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)

    def fx(z, dt, u):
        d = m.discretize(dt)
        eth = np.exp(ref.Ftheta * dt)
        return np.concatenate([d.step(z[:nx], u, ref._p_full(z[nx:])), eth * z[nx:]])

    def hx(z):
        return m.h(z[:nx], ref._p_full(z[nx:]))

    dt0 = float(t[1] - t[0])
    f = UnscentedKalmanFilter(dim_x=n, dim_z=m.ny, dt=dt0, hx=hx, fx=fx, points=pts)
    f.x = np.concatenate([c.x0, c.theta0]).astype(float)
    f.P = np.array(c.P0, float)
    f.R = np.array(c.R, float)
    ref.z = f.x.copy()
    f.Q = ref._discrete_noise(U[0], dt0)
    out = np.empty((len(t), n))
    for k in range(len(t)):
        if k:
            f.predict(dt=float(t[k] - t[k - 1]), u=U[k - 1])
        f.update(Y[k])
        out[k] = f.x
    return out


# ----------------------------------------------------------------------------- estimator benchmarks
def _ours_run(cfg, t, Y, U, kind="ekf"):
    import numpy as np

    from fdi_ros.estimation.ekf import ParameterEKF
    from fdi_ros.estimation.ukf import UnscentedEstimator
    f = (UnscentedEstimator if kind == "ukf" else ParameterEKF)(cfg)
    out = np.empty((len(t), f.n))
    step = f.step
    for k in range(len(t)):
        out[k] = step(float(t[k]), Y[k], U[k]).z
    return out


def _ours_stream(cfg, t, Y, U):
    """The whole stream in one compiled loop (``ParameterEKF.run_arrays``, what the offline
    evaluation uses); the (K, n) estimates."""
    from fdi_ros.estimation.ekf import ParameterEKF
    got = ParameterEKF(cfg).run_arrays(t, Y, U)
    if got is None:
        raise RuntimeError("the whole-stream loop refused the benchmark stream")
    return got[0]


def _timed(fn, *a):
    t0 = time.perf_counter()
    r = fn(*a)
    return time.perf_counter() - t0, r


def bench_estimator(name: str, quick: bool, repeat: int) -> dict:
    """Throughput of one estimator, ours (fast where it exists, plain) beside FilterPy."""
    import dataclasses

    import numpy as np

    from fdi_ros.tools.common import load_estimator
    rotor = name.startswith("rotor")
    kind = "ukf" if name == "rotor_ukf" else "ekf"
    cfg = load_estimator("rotor" if rotor else name)
    if rotor:
        n_fast = n_base = (200 if quick else (2000 if kind == "ekf" else 1000))
        t, Y, U = rotor_stream(n_fast)
        variants = {"ours": cfg}
    else:
        n_base = 60 if quick else (3000 if name == "ekf_l" else 1500)
        n_fast = 600 if quick else 60000
        t, Y, U = actuator_stream(n_fast)
        # the shipped presets say backend: auto, so the plain path is forced explicitly
        variants = {"ours": dataclasses.replace(cfg, backend="numba"),
                    "plain": dataclasses.replace(cfg, backend="numpy")}
    tb, Yb, Ub = t[:n_base], Y[:n_base], U[:n_base]
    base_fn = filterpy_ukf_run if kind == "ukf" else filterpy_ekf_run
    # warm-up (numba compile/cache load, imports) and the agreement check on the same stream
    z_ours = _ours_run(variants["ours"], tb, Yb, Ub, kind)
    z_base = base_fn(cfg, tb, Yb, Ub)
    scale = np.maximum(np.abs(z_base).max(axis=0), 1e-300)
    agree = float((np.abs(z_ours - z_base) / scale).max())
    stream = not rotor
    if stream:   # warm-up and check: the stream loop gives the per-step path's estimates
        z_st = _ours_stream(variants["ours"], tb, Yb, Ub)
        agree_stream = float((np.abs(z_st - z_ours) / scale).max())
    rates = {k: [] for k in list(variants) + ["filterpy"] + (["stream"] if stream else [])}
    ratios = []
    ratios_st = []
    for _ in range(repeat):
        s_ours, _ = _timed(_ours_run, variants["ours"], t, Y, U, kind)
        rates["ours"].append(len(t) / s_ours)
        if stream:
            s_st, _ = _timed(_ours_stream, variants["ours"], t, Y, U)
            rates["stream"].append(len(t) / s_st)
        s_base, _ = _timed(base_fn, cfg, tb, Yb, Ub)
        rates["filterpy"].append(len(tb) / s_base)
        if "plain" in variants:
            s_pl, _ = _timed(_ours_run, variants["plain"], tb, Yb, Ub, kind)
            rates["plain"].append(len(tb) / s_pl)
        ratios.append(rates["ours"][-1] / rates["filterpy"][-1])
        if stream:
            ratios_st.append(rates["stream"][-1] / rates["filterpy"][-1])
    res = {"name": name, "states": int(z_ours.shape[1]), "samples": len(t),
           "baseline_samples": len(tb), "repeat": repeat,
           "backend": variants["ours"].backend, "agreement_with_filterpy": agree}
    if stream:
        res["stream_over_filterpy"] = {"min": min(ratios_st), "median": statistics.median(ratios_st),
                                       "max": max(ratios_st)}
        res["stream_vs_per_step_max_difference"] = agree_stream
    for k, v in rates.items():
        res[f"{k}_samples_per_s"] = {"min": min(v), "median": statistics.median(v), "max": max(v)}
    res["ours_over_filterpy"] = {"min": min(ratios), "median": statistics.median(ratios), "max": max(ratios)}
    if "plain" in rates:
        r2 = [a / b for a, b in zip(rates["ours"], rates["plain"])]
        res["ours_over_plain"] = {"min": min(r2), "median": statistics.median(r2), "max": max(r2)}
    if rotor:
        res["real_time_factor"] = {k: v / (1.0 / float(t[1] - t[0]))
                                   for k, v in res["ours_samples_per_s"].items()}
    return res


def _fmt_rate(d):
    return f"{d['median']:>10,.0f}/s (min {d['min']:,.0f}, max {d['max']:,.0f})"


def print_estimator(r: dict) -> None:
    us = 1e6 / r["ours_samples_per_s"]["median"]
    print(f"{r['name']:<10} {r['states']:>3} states  per-step[{r['backend']}] {_fmt_rate(r['ours_samples_per_s'])} "
          f"= {us:.1f} us/step")
    if "stream_samples_per_s" in r:
        us = 1e6 / r["stream_samples_per_s"]["median"]
        print(f"{'':<14} stream loop {_fmt_rate(r['stream_samples_per_s'])} = {us:.1f} us/step; "
              f"stream/filterpy median {r['stream_over_filterpy']['median']:.1f}x "
              f"(min {r['stream_over_filterpy']['min']:.1f}x); same estimates as per-step "
              f"(max difference {r['stream_vs_per_step_max_difference']:.1e})")
    if "plain_samples_per_s" in r:
        print(f"{'':<14} ours[numpy] {_fmt_rate(r['plain_samples_per_s'])}   ours/plain median "
              f"{r['ours_over_plain']['median']:.1f}x (min {r['ours_over_plain']['min']:.1f}x)")
    print(f"{'':<14} filterpy    {_fmt_rate(r['filterpy_samples_per_s'])}   ours/filterpy median "
          f"{r['ours_over_filterpy']['median']:.1f}x (min {r['ours_over_filterpy']['min']:.1f}x, "
          f"max {r['ours_over_filterpy']['max']:.1f}x)")
    print(f"{'':<14} estimates vs filterpy: max difference {r['agreement_with_filterpy']:.1e} of range"
          + (f"; real time x{r['real_time_factor']['median']:.1f}" if "real_time_factor" in r else ""))


# ----------------------------------------------------------------------------- Monte-Carlo
def bench_montecarlo(quick: bool) -> dict:
    n = 10 if quick else 1000
    cmd = [sys.executable, "-m", "fdi_ros.cli", "eval", "--monte-carlo", str(n), "--set", "4",
           "--backend", "numba"]
    env = dict(os.environ)
    env.pop("OPENBLAS_NUM_THREADS", None)
    env.pop("OMP_NUM_THREADS", None)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    res = {"name": "montecarlo", "runs": n, "wall_s": wall, "returncode": p.returncode,
           "command": " ".join(["fdi"] + cmd[3:]), "jobs": os.cpu_count(), "output": p.stdout.strip()}
    if p.returncode:
        res["stderr"] = p.stderr[-2000:]
    return res


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write every figure to this JSON file")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (smoke test), figures meaningless")
    ap.add_argument("--only", nargs="+", metavar="NAME", choices=ALL, help=f"subset of {', '.join(ALL)}")
    ap.add_argument("--repeat", type=int, default=0, help="repetitions of each timed pair (default 5; quick 1)")
    a = ap.parse_args(argv)
    if not _single_thread_env():
        # BLAS threads halve the small-matrix speed: re-run this process single-threaded
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        return subprocess.call([sys.executable, os.path.abspath(__file__)] + argv, env=env)
    names = a.only or list(ALL)
    repeat = a.repeat or (1 if a.quick else 5)
    out = {"machine": machine(), "command": "fdi bench " + " ".join(argv), "quick": a.quick,
           "results": {}}
    m = out["machine"]
    print(f"machine: {m['nproc']} cores, {m['cpu']}; python {m['python']}, numpy {m['numpy']}, "
          f"scipy {m['scipy']}, numba {m['numba']}, filterpy {m['filterpy']}; one BLAS thread")
    rc = 0
    for name in names:
        if name in ESTIMATORS:
            r = bench_estimator(name, a.quick, repeat)
            print_estimator(r)
        elif name in PIPELINE:
            import pipeline_bench as bench_pipeline
            r = bench_pipeline.run(name, a.quick)
            bench_pipeline.print_result(r)
        elif name == "fleet":
            import fleet as bench_fleet
            r = bench_fleet.run(quick=a.quick, relay=True)
            bench_fleet.print_result(r)
            if any(row["lost"] for row in r["rows"]):
                rc = 1
                print("fleet: samples lost (see the table)", file=sys.stderr)
        else:
            r = bench_montecarlo(a.quick)
            print(f"montecarlo  `{r['command']}` on {r['jobs']} cores: wall {r['wall_s']:.1f} s "
                  f"(exit {r['returncode']})")
            if r["returncode"]:
                rc = 1
                print(r.get("stderr", ""), file=sys.stderr)
        out["results"][name] = r
        sys.stdout.flush()
    res = out["results"]
    for key, src in (("ekf_l_samples_per_s", "ekf_l"), ("ekf_nl_samples_per_s", "ekf_nl"),
                     ("rotor_ekf_samples_per_s", "rotor_ekf"), ("rotor_ukf_samples_per_s", "rotor_ukf")):
        if src in res:
            out[key] = res[src]["ours_samples_per_s"]["median"]
    for key, src in (("ekf_l_stream_samples_per_s", "ekf_l"), ("ekf_nl_stream_samples_per_s", "ekf_nl")):
        if src in res and "stream_samples_per_s" in res[src]:
            out[key] = res[src]["stream_samples_per_s"]["median"]
    if "fleet" in res:
        out["fleet_cpu_ms_per_actuator_sample"] = res["fleet"]["cpu_ms_per_actuator_sample"]
        out["pair_cpu_ms_per_sample"] = res["fleet"].get("pair_cpu_ms_per_sample")
        out["relay_cpu_ms_per_sample"] = res["fleet"].get("relay_cpu_ms_per_sample")
    if "ekf_nl" in res:
        out["filterpy_ekf_nl_samples_per_s"] = res["ekf_nl"]["filterpy_samples_per_s"]["median"]
        out["ekf_nl_over_filterpy"] = res["ekf_nl"]["ours_over_filterpy"]["median"]
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2, default=float)
        print(f"wrote {a.json}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
