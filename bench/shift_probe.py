"""Design probe for issue 15 (deliverables 3-5): estimator + detector presets on shift runs.

Runs the given estimator + detector presets over continuous-operation runs of the harness
(:func:`fdi_ros.sim.shift.draw` / ``simulate_shift``: sets 3/4 noise, loads coming and going,
intermittent current and sensor faults) through ``evaluation.runner.run`` and prints the
episode scores of :mod:`fdi_ros.evaluation.episodes` (detected, delay, clear time,
false-alarm samples and episodes per hour) per set and in total. ``--calibrate`` instead runs
fault-free shift runs (calibration seeds, loads and reference moves only) and prints the
largest statistic of every fault after the warm-up: the basis of the thresholds of
``config/detector_ekf_nl_shift.yaml``.

    .venv/bin/python bench/shift_probe.py --est ekf_nl_shift --det detector_ekf_nl_shift --runs 4
    .venv/bin/python bench/shift_probe.py --est ekf_nl_shift --det detector_ekf_nl_shift --calibrate --runs 6
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import max_statistics, run
from fdi_ros.sim import shift
from fdi_ros.tools.common import load_estimator, load_rules


def _job(args):
    est, det, setn, seed, dur, family, purpose, faultfree = args
    cfg = load_estimator(est)
    rules = load_rules(det)
    kw = dict(family=family, purpose=purpose)
    if faultfree:
        kw.update(n_current=(0, 0), n_sensor=(0, 0))
    sc = shift.draw(setn, seed, dur, **kw)
    if faultfree:
        sc = dataclasses.replace(sc, episodes=tuple(e for e in sc.episodes if e.kind == "load"))
    sim = shift.simulate_shift(sc)
    rr = run(sim, cfg, rules)
    if faultfree:
        oc = {r.fault: r.on_count for r in rules}
        return {"name": sc.name, "max": max_statistics(rr, warmup=0.5, on_count=oc)}
    sc_ = E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())
    return {"name": sc.name, "set": setn, "score": sc_}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--est", default="ekf_nl")
    ap.add_argument("--det", default="detector_ekf_nl")
    ap.add_argument("--sets", default="3,4")
    ap.add_argument("--runs", type=int, default=2, help="runs per set")
    ap.add_argument("--seed0", type=int, default=None, help="default: 20000 (10000 with --calibrate)")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--family", default="main")
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default="")
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args(argv)
    sets = [int(x) for x in a.sets.split(",")]
    seed0 = a.seed0 if a.seed0 is not None else (10000 if a.calibrate else 20000)
    purpose = "calibration" if seed0 < shift.EVALUATION_SEED0 else "evaluation"
    jobs = [(a.est, a.det, s, seed0 + i, a.duration, a.family, purpose, a.calibrate)
            for s in sets for i in range(a.runs)]
    t0 = time.time()
    with ProcessPoolExecutor(a.jobs) as ex:
        res = list(ex.map(_job, jobs))
    if a.calibrate:
        for r in res:
            print(r["name"], {k: round(v, 4) for k, v in r["max"].items()})
        keys = res[0]["max"]
        print("max", {k: round(max(r["max"][k] for r in res), 4) for k in keys})
    else:
        for s in sets + [None]:
            sub = [r["score"] for r in res if s is None or r["set"] == s]
            print(f"{'all' if s is None else f'set {s}'}: {a.est} + {a.det} ({a.family})")
            print(E.format_summary(E.summarize(sub)))
            if s is not None and a.family == "same_sign":
                print("  same-sign episodes only:")
                print(E.format_summary(E.summarize(sub, select=lambda e: "same_sign" in e["tags"]), "    "))
        if a.verbose:
            for r in res:
                for f, v in r["score"].items():
                    miss = [round(e["onset"], 2) for e in v["episodes"] if not e["detected"]]
                    fa = [(x["start"], x["stop"], x["cause"]) for x in v["false_alarm_episodes"][:6]]
                    print(f"    {r['name']} {f}: missed {miss}; FA {fa}")
    print(f"({time.time() - t0:.0f} s wall)", file=sys.stderr)
    if a.json:
        json.dump(res, open(a.json, "w"), indent=1, default=float)


if __name__ == "__main__":
    main()
