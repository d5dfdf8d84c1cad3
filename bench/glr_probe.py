"""Probe of the Willsky–Jones innovation GLR (fdi_ros.estimation.glr) on shift runs (issue 15).

Three modes, each over shift runs of the harness (sets 3 and 4 alternately, calibration
seeds 10000+ unless ``--evaluation``):

* ``--events``: at every load onset/removal, current-fault onset/end and reference move,
  the GLR's ℓ_fa and ℓ_Ql ``--decide`` samples after the onset sample, and the shape
  measure r = (ℓ_Ql − ℓ_fa)/max(ℓ) (r > 0: the transient says "load", r < 0: "current");
  plus the largest ℓ away from every event (the noise floor). ``--plant soft`` simulates
  the filter's own soft model instead of the complex plant (the matched-model check);
  ``--params '{"beta": 0}'`` changes the plant's parameters; ``--grid PHASE`` moves every
  load and current-fault step to PHASE (0–1) of its sample interval (0: on a sample instant),
  where the drawn runs put them anywhere within it.
* ``--calibrate``: fault-free runs (loads and moves only): the largest ledger statistic
  (the seed's rule: C = 1.1 × that).
* default: runs with faults, the current alarm ``statistic > C`` scored per episode by
  :mod:`fdi_ros.evaluation.episodes` (the issue's table, current fault only).

    .venv/bin/python bench/glr_probe.py --events --runs 2 --duration 150
    .venv/bin/python bench/glr_probe.py --calibrate --runs 4 --ledger '{"shape_weight": 0.3}'
    .venv/bin/python bench/glr_probe.py --runs 10 --duration 300 --evaluation --C 6.6 --ledger '{...}'
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from multiprocessing import get_context

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.estimation.ekf import ParameterEKF
from fdi_ros.estimation.glr import GLRConfig, GLRLedger, InnovationGLR, LedgerConfig
from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import measurement_arrays
from fdi_ros.sim import shift
from fdi_ros.tools.common import load_estimator


def _on_grid(sc, phase: float):
    """``sc`` with every load and current-fault onset and end moved to ``phase`` of its
    sample interval (the sensor ramps and the reference keep their times)."""
    T = sc.T

    def q(x):
        return round(math.floor(x / T + 1e-9) * T + phase * T, 9)

    eps = tuple(e if e.kind == "position_sensor" else dataclasses.replace(e, onset=q(e.onset), end=q(e.end))
                for e in sc.episodes)
    return dataclasses.replace(sc, episodes=eps)


def _sim(setn, seed, dur, purpose, faultfree, plant, params, grid=None):
    kw = dict(purpose=purpose)
    if faultfree:
        kw.update(n_current=(0, 0), n_sensor=(0, 0))
    sc = shift.draw(setn, seed, dur, **kw)
    if faultfree:
        sc = dataclasses.replace(sc, episodes=tuple(e for e in sc.episodes if e.kind == "load"))
    if plant:
        sc = dataclasses.replace(sc, model=plant)
    if grid is not None:
        sc = _on_grid(sc, grid)
    p = None
    if params:
        from fdi_ros.models.actuator import ActuatorParams
        p = ActuatorParams().with_(**params)
    return sc, shift.simulate_shift(sc, params=p)


def _job(a):
    mode, setn, seed, dur, est, gkw, lkw, C, purpose, plant, params, decide, grid = a
    sc, sim = _sim(setn, seed, dur, purpose, mode == "calibrate", plant, params, grid)
    ekf = ParameterEKF(load_estimator(est))
    glr = InnovationGLR(ekf, GLRConfig(**gkw))
    led = GLRLedger(glr, LedgerConfig(**lkw))
    t, Y, U = measurement_arrays(sim, 0.978)
    K = len(t)
    L = np.zeros((K, 2))
    stat = np.zeros(K)
    ia, iq = glr.cfg.jumps.index("f_a"), glr.cfg.jumps.index("Q_l")
    t0 = time.perf_counter()
    for k in range(K):
        if mode == "events":
            _, ev = glr.step(float(t[k]), Y[k], U[k])
            L[k] = ev.ell[ia], ev.ell[iq]
        else:
            led.step(float(t[k]), Y[k], U[k])
            stat[k] = led.statistic
    us = (time.perf_counter() - t0) / K * 1e6
    out = dict(set=setn, seed=seed, us=us)
    eps = sc.fault_episodes()
    if mode == "events":
        evs = [(m, "move") for m in sc.moves()]
        for kind, lst in eps.items():
            if kind == "position_sensor":
                continue
            nm = "load" if kind == "load" else "current"
            evs += [(e["onset"], nm + "_onset") for e in lst] + [(e["end"], nm + "_end") for e in lst]
        mask = np.ones(K, bool)
        mask[:50] = False
        rows = []
        for tt, kind in evs:
            k0 = int(np.searchsorted(t, tt))
            mask[max(0, k0 - 2):k0 + 20] = False
            if k0 + decide < K:
                la, lq = L[k0 + decide]
                rows.append((kind, float(la), float(lq)))
        for e in eps.get("position_sensor", []):
            mask[int(np.searchsorted(t, e["onset"])):int(np.searchsorted(t, e["end"])) + 20] = False
        out.update(rows=rows, floor=float(L[mask].max()))
        return out
    if mode == "calibrate":
        out["max"] = float(stat[t >= 0.5].max())
        return out
    act = {"actuator_current": stat > C, "position_sensor": np.zeros(K, bool)}
    out["score"] = E.score_run(t, act, eps, sc.moves())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--est", default="ekf_nl")
    ap.add_argument("--runs", type=int, default=2, help="runs per set")
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--evaluation", action="store_true", help="evaluation seeds 20000+ (default calibration 10000+)")
    ap.add_argument("--events", action="store_true")
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--C", type=float, default=0.0, help="current alarm: ledger statistic > C")
    ap.add_argument("--glr", default="{}", help="GLRConfig keywords (JSON)")
    ap.add_argument("--ledger", default="{}", help="LedgerConfig keywords (JSON)")
    ap.add_argument("--plant", default="", help="simulate this model instead of the complex plant (soft)")
    ap.add_argument("--params", default="", help="plant parameters (JSON), e.g. '{\"beta\": 0}'")
    ap.add_argument("--decide", type=int, default=4, help="--events: samples after the onset sample")
    ap.add_argument("--grid", type=float, default=None,
                    help="put every load and current step at this phase (0-1) of its sample interval")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    if a.grid is not None and not 0.0 <= a.grid < 1.0:
        ap.error(f"--grid must be a phase in [0, 1), got {a.grid}")
    mode = "events" if a.events else ("calibrate" if a.calibrate else "score")
    purpose = "evaluation" if a.evaluation else "calibration"
    s0 = 20000 if a.evaluation else 10000
    gkw, lkw = json.loads(a.glr), json.loads(a.ledger)
    params = json.loads(a.params) if a.params else None
    jobs = [(mode, s, s0 + r, a.duration, a.est, gkw, lkw, a.C, purpose, a.plant, params, a.decide, a.grid)
            for r in range(a.runs) for s in (3, 4)]
    t0 = time.time()
    with get_context("spawn").Pool(a.jobs) as p:
        res = p.map(_job, jobs)
    print(f"{len(res)} runs × {a.duration:g} s ({purpose} seeds), wall {time.time() - t0:.0f} s, "
          f"GLR + filter {np.mean([r['us'] for r in res]):.0f} µs per sample")
    if mode == "events":
        print(f"ℓ {a.decide} samples after the onset sample; r = (ℓ_Ql − ℓ_fa)/max ℓ "
              f"(> 0: the transient says load)")
        for kind in ("load_onset", "load_end", "current_onset", "current_end", "move"):
            for setn in (3, 4):
                rows = [x for r in res if r["set"] == setn for x in r["rows"] if x[0] == kind]
                if not rows:
                    continue
                lm = np.array([max(x[1], x[2]) for x in rows])
                rr = np.array([(x[2] - x[1]) / max(x[1], x[2], 1e-12) for x in rows])
                want = rr > 0 if kind.startswith("load") else rr < 0
                print(f"  {kind:13s} set {setn} n={len(rows):3d}  max ℓ p5/p50/p95 "
                      f"{np.percentile(lm, 5):7.1f} {np.percentile(lm, 50):7.1f} {np.percentile(lm, 95):7.1f}"
                      f"  r p5/p50/p95 {np.percentile(rr, 5):+.3f} {np.percentile(rr, 50):+.3f} "
                      f"{np.percentile(rr, 95):+.3f}" + ("" if kind == "move" else f"  right sign {want.mean():.0%}"))
        print("  noise floor (largest ℓ away from events) per run:", [round(r["floor"], 1) for r in res])
        return 0
    if mode == "calibrate":
        m = max(r["max"] for r in res)
        print(f"largest fault-free ledger statistic {m:.3f} (per run {[round(r['max'], 2) for r in res]}); "
              f"C = 1.1 × = {1.1 * m:.3f}")
        return 0
    s = E.summarize([r["score"] for r in res])
    print(f"C = {a.C:g}")
    print(E.format_summary({"actuator_current": s["actuator_current"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
