"""Tuning sweep for the load as an explicit unknown-input state (issue 15, deliverable 3).

The soft model has the load torque Q_l as an exogenous parameter, so the generic EKF-NL can
estimate it beside f_a and f_s (``estimate: [f_a, f_s, Q_l]``). How a load step and a current
step split between f̂_a and Q̂_l follows the pseudonoise ratio Q2[f_a] : Q2[Q_l] and the decays.
This script sweeps those settings on *calibration* shift runs (seeds 10000–19999, main family,
sets 3 and 4) and scores each by a fixed criterion: the current test is the seed's test in
amperes (rule ``level``, one-sided, b = 0: alarm while f̂_a > C for 2 samples); C is the seed's
calibration rule (1.1 × the largest fault-free statistic, a fault-free sample being outside
every current episode's [onset, end + 0.2 s], after 0.5 s of warm-up; the statistic as
``on_count`` 2 sees it, i.e. the smaller of two consecutive samples); with that C, the figure
is the share of current episodes detected in [onset, end + 0.05 s] and their delay. A
configuration whose removals push f̂_a up needs a large C and so loses detections.

    .venv/bin/python bench/load_state_sweep.py --runs 4 --grid q2                # Q2 grid, no decay
    .venv/bin/python bench/load_state_sweep.py --runs 4 --q2fa 0.16 --q2ql 100 --dfa 0,0.005 --dql 0
    .venv/bin/python bench/load_state_sweep.py --runs 4 --reference --dfa 0.005 --dql 0.005 --tau 0,1

``--reference`` adds ekf_nl_shift (no Q_l state) under the same rule; ``--tau`` scores the
``level`` rule against a slow baseline; ``--q1nl``, ``--q1nm`` and ``--vsmooth`` vary Q1 on
n_l and n_m and the filter's friction width. The last column, the *step share*, is the settled
step of f̂_a after an event over the true step (a load as −Q_l/15 A): a filter that separated
the two would show ≈ 1 for current faults and ≈ 0 for loads (docs/CONTINUOUS_DESIGN.md).
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

BASE = "config/ekf_nl_shift.yaml"
NKQ = 15.0  # N·m of load per A of current (gear ratio × torque constant)


def config_dict(q2fa, q2ql, dfa, dql, q1nl=100.0, q1nm=100.0, vsmooth=None, p0ql=1.0, dfs=0.01):
    """The estimator parameters of ``ekf_nl_shift`` with Q_l as a third estimated parameter."""
    from fdi_ros.tools.common import config_path, load_params
    d = dict(load_params(config_path(BASE), "estimator"))
    d["preset"] = "ekf_nl_load_sweep"
    d["estimate"] = ["f_a", "f_s", "Q_l"]
    d["Q1"] = list(d["Q1"])
    d["Q1"][2] = float(q1nm)
    d["Q1"][3] = float(q1nl)
    d["Q2"] = [float(q2fa), 2.5e-5, float(q2ql)]
    d["P0"] = list(d["P0"]) + [float(p0ql)]
    d["theta_decay"] = [float(dfa), float(dfs), float(dql)]
    d["load_compensation"] = 0.0
    if vsmooth is not None:
        d["plant.vsmooth"] = float(vsmooth)
    return d


def _sim_job(args):
    setn, seed, dur = args
    from fdi_ros.sim import shift
    sc = shift.draw(setn, seed, dur, purpose="calibration")
    sim = shift.simulate_shift(sc)
    return (setn, seed), sim


def _est_job(args):
    key, d, sim = args
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.estimation.ekf import ParameterEKF
    from fdi_ros.evaluation.runner import measurement_arrays
    cfg = EKFConfig.from_dict(d)
    ekf = ParameterEKF(cfg)
    ekf.reset()
    t, Y, U = measurement_arrays(sim, float(cfg.plant.get("alpha", 0.978)))
    z, sg, nis = ekf.run_arrays(t, Y, U)[:3]
    ia = ekf.names.index("f_a")
    ql = z[:, ekf.names.index("Q_l")] if "Q_l" in ekf.names else np.full(len(t), np.nan)
    return key, {"t": t, "fa": z[:, ia], "ql": ql, "sfa": sg[:, ia]}


def pair_stat(x):
    """The statistic as a 2-sample confirmation sees it: min of each sample and the one before."""
    y = np.minimum(x, np.concatenate([[-np.inf], x[:-1]]))
    return np.where(np.isfinite(y), y, -np.inf)


def baseline_dev(t, x, tau):
    """x − b with b following x at time constant ``tau`` (rule ``level`` with ``tau`` > 0; b is
    not frozen here, which changes nothing before the first alarm of an episode)."""
    if tau <= 0:
        return x
    b = np.empty_like(x)
    bk = x[0]
    for k in range(len(x)):
        if k and np.isfinite(x[k]):
            bk += min(1.0, (t[k] - t[k - 1]) / tau) * (x[k] - bk)
        b[k] = bk
    return x - b


def score(traces, sims, warmup=0.5, clear_grace=0.2, grace=0.05, tau=0.0):
    """C by the seed's rule on fault-free samples, then detection and delay at that C."""
    maxff, per = -np.inf, []
    for key, tr in traces.items():
        t = tr["t"]
        fa = baseline_dev(t, tr["fa"], tau)
        eps = sims[key].scenario.fault_episodes()["actuator_current"]
        ff = t >= warmup
        for e in eps:
            ff &= ~((t >= e["onset"]) & (t < e["end"] + clear_grace))
        s = pair_stat(fa)
        maxff = max(maxff, float(np.max(s[ff])))
        per.append((t, s, eps))
    C = 1.1 * maxff
    det, delays, n = 0, [], 0
    for t, s, eps in per:
        for e in eps:
            n += 1
            w = (t >= e["onset"]) & (t <= e["end"] + grace) & (s > C)
            if w.any():
                det += 1
                delays.append(float(t[np.argmax(w)] - e["onset"]))
    # f̂_a at load removals / onsets: the mean over samples 3..10 after the event
    rem, ons, ql_err = [], [], []
    for key, tr in traces.items():
        t = tr["t"]
        for e in sims[key].scenario.fault_episodes()["load"]:
            for tev, lst in ((e["end"], rem), (e["onset"], ons)):
                k = np.searchsorted(t, tev)
                if k + 10 < len(t):
                    lst.append(float(np.mean(tr["fa"][k + 3:k + 10])))
            k = np.searchsorted(t, e["end"]) - 1
            ql_err.append(float(tr["ql"][k] - e["size"]))
    # the split: the step of f̂_a (mean of samples 3..10 after the onset minus the 6 before) as a
    # share of the true step, for current faults and for loads (a load Q_l as −Q_l / 15 A:
    # N·Kq = 15 N·m/A, the ambiguous_load factor of detector_ekf_l.yaml)
    share = {"actuator_current": [], "load": []}
    for key, tr in traces.items():
        t, fa = tr["t"], tr["fa"]
        eps = sims[key].scenario.fault_episodes()
        for kind, lst in share.items():
            for e in eps[kind]:
                k = np.searchsorted(t, e["onset"])
                if k >= 6 and k + 10 < len(t):
                    true = e["size"] if kind == "actuator_current" else -e["size"] / NKQ
                    lst.append(float((np.mean(fa[k + 3:k + 10]) - np.mean(fa[k - 6:k])) / true))
    d = np.array(delays) if delays else np.array([np.nan])
    return {"C": C, "detected": det, "episodes": n, "rate": det / max(n, 1),
            "delay_med": float(np.median(d)), "delay_p95": float(np.percentile(d, 95)),
            "fa_after_removal_p95": float(np.percentile(rem, 95)),
            "fa_after_onset_p5": float(np.percentile(ons, 5)),
            "ql_err_at_end_med": float(np.median(np.abs(ql_err))),
            "share_current": float(np.median(share["actuator_current"])),
            "share_load": float(np.median(share["load"]))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="calibration runs per set (seeds 10000..)")
    ap.add_argument("--sets", default="3,4")
    ap.add_argument("--seed0", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--q2fa", default="0.04,0.16,0.64")
    ap.add_argument("--q2ql", default="25,100,400")
    ap.add_argument("--dfa", default="0")
    ap.add_argument("--dql", default="0")
    ap.add_argument("--q1nl", default="100")
    ap.add_argument("--q1nm", default="100")
    ap.add_argument("--vsmooth", default="0.5", help="the filter's tanh friction width [rad/s]")
    ap.add_argument("--tau", default="0", help="baseline time constants of the level rule [s]")
    ap.add_argument("--reference", action="store_true", help="also score ekf_nl_shift (no Q_l state)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    from fdi_ros.sim import shift
    fl = lambda s: [float(v) for v in s.split(",")]
    sets = [int(v) for v in a.sets.split(",")]
    keys = [(s, a.seed0 + i) for s in sets for i in range(a.runs)]
    for _, seed in keys:
        shift.check_seed(seed, "calibration")
    grid = list(itertools.product(fl(a.q2fa), fl(a.q2ql), fl(a.dfa), fl(a.dql), fl(a.q1nl), fl(a.q1nm), fl(a.vsmooth)))
    if a.reference:
        grid = [None] + grid
    from concurrent.futures import ProcessPoolExecutor
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        sims = dict(ex.map(_sim_job, [(s, seed, a.duration) for s, seed in keys]))
        print(f"simulated {len(sims)} calibration runs in {time.perf_counter() - t0:.0f} s", flush=True)
        rows = []
        print("| Q2[f_a] | Q2[Q_l] | decay f_a | decay Q_l | Q1[n_l] | Q1[n_m] | vsmooth | tau [s] | C [A] | detected | delay med / p95 [s] "
              "| f̂_a after removal p95 [A] | f̂_a after onset p5 [A] | \\|Q̂_l − Q_l\\| at end, median [N·m] | f̂_a step share, current / load |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for g in grid:
            if g is None:
                from fdi_ros.tools.common import config_path, load_params
                d = dict(load_params(config_path(BASE), "estimator"))
            else:
                d = config_dict(g[0], g[1], g[2], g[3], q1nl=g[4], q1nm=g[5], vsmooth=g[6])
            traces = dict(ex.map(_est_job, [(k, d, sims[k]) for k in keys]))
            for tau in fl(a.tau):
                r = score(traces, sims, tau=tau)
                r.update(dict(zip(("q2fa", "q2ql", "dfa", "dql", "q1nl", "q1nm", "vsmooth"), g or ["ekf_nl_shift"] * 7)), tau=tau)
                rows.append(r)
                lead = "ekf_nl_shift (f_a, f_s) | | | | | | " if g is None else f"{g[0]:g} | {g[1]:g} | {g[2]:g} | {g[3]:g} | {g[4]:g} | {g[5]:g} | {g[6]:g}"
                print(f"| {lead} | {tau:g} | {r['C']:.3f} | "
                    f"{100 * r['rate']:.1f} % ({r['detected']}/{r['episodes']}) | {r['delay_med']:.3f} / "
                    f"{r['delay_p95']:.3f} | {r['fa_after_removal_p95']:+.2f} | {r['fa_after_onset_p5']:+.2f} | "
                    f"{r['ql_err_at_end_med']:.1f} | {r['share_current']:.2f} / {r['share_load']:.2f} |",
                    flush=True)
    print(f"wall {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
