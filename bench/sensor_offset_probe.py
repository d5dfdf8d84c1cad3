"""Design probe for the position-sensor half of issue 15: the f_s undershoot after an offset's
removal, the calibration of the ``offset`` rule and offsets held longer than the harness's.

Three modes, all on calibration seeds (10000 up) unless ``--seed0`` says otherwise:

- ``--trace``: one shift run; per sample around the end of every sensor episode: true f_s,
  f̂_s, σ(f_s), ŝ0 − s0 (the filter's position error), the NIS and the sensor alarm. With the
  seed's f_s decay the position error grows during the hold by what the decay takes out of
  f̂_s, and f̂_s undershoots by that much at the removal.
- ``--calibrate``: the largest sensor statistic (after the warm-up, gated samples 0, the
  running minimum over ``on_count``) over shift runs without sensor faults: ``--runs`` seeds
  per set, each once without any fault and once with current faults only. C = 1.1 × that.
- ``--long-hold``: runs with loads and moves plus three offsets held 5 s, 30 s and 1 s; the
  share of the held time alarmed, the delay and clear time of each, and the false alarms.

    .venv/bin/python bench/sensor_offset_probe.py --calibrate --runs 10
    .venv/bin/python bench/sensor_offset_probe.py --long-hold --est ekf_nl_shift --det detector_ekf_nl_shift
    .venv/bin/python bench/sensor_offset_probe.py --trace --set 4 --seed0 10001 --est ekf_nl
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import max_statistics, run
from fdi_ros.sim import shift
from fdi_ros.sim.shift import Episode
from fdi_ros.tools.common import load_estimator, load_rules

SENSOR = "position_sensor"


def _purpose(seed):
    return "calibration" if seed < shift.EVALUATION_SEED0 else "evaluation"


def _calibrate_job(args):
    est, det, setn, seed, dur, currents = args
    kw = dict(n_sensor=(0, 0)) if currents else dict(n_sensor=(0, 0), n_current=(0, 0))
    sc = shift.draw(setn, seed, dur, purpose=_purpose(seed), **kw)
    rules = [dataclasses.replace(r, C=np.inf, h=np.inf) for r in load_rules(det)]
    rr = run(shift.simulate_shift(sc), load_estimator(est), rules)
    oc = {r.fault: r.on_count for r in rules}
    m = max_statistics(rr, warmup=0.5, on_count=oc)[SENSOR]
    return sc.name + ("_cur" if currents else "_nofault"), m


def _long_hold_job(args):
    est, det, setn, seed = args
    sc = shift.draw(setn, seed, 120.0, purpose=_purpose(seed), n_current=(0, 0), n_sensor=(0, 0))
    F = sc.F_s
    eps = list(sc.episodes) + [Episode(SENSOR, 10.0, 15.2, 1.2 * F, 0.2),
                               Episode(SENSOR, 30.0, 60.2, -1.2 * F, 0.2),
                               Episode(SENSOR, 70.0, 71.0, 1.5 * F, 0.2)]
    sc = dataclasses.replace(sc, episodes=tuple(sorted(eps, key=lambda e: e.onset)))
    sim = shift.simulate_shift(sc)
    rr = run(sim, load_estimator(est), load_rules(det))
    s = E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())[SENSOR]
    act = rr.active[SENSOR]
    rows = []
    for e in s["episodes"]:
        held = (rr.t >= e["onset"] + 0.2) & (rr.t < e["end"])
        rows.append((round(e["end"] - e["onset"] - 0.2, 1), e["delay"], e["clear_time"],
                     float(act[held].mean())))
    return sc.name, rows, [(x["start"], x["stop"], x["cause"]) for x in s["false_alarm_episodes"]]


def _trace(est, det, setn, seed, dur):
    sc = shift.draw(setn, seed, dur, purpose=_purpose(seed))
    sim = shift.simulate_shift(sc)
    rr = run(sim, load_estimator(est), load_rules(det))
    fs, sfs = rr.series("f_s")
    s0, _ = rr.series("s0")
    err = s0 - sim.x_true[:, 4]
    act = rr.active[SENSOR]
    for e in sc.fault_episodes().get(SENSOR, []):
        print(f"-- offset {1e3 * e['size']:+.1f} mrad, {e['onset']:.2f}-{e['end']:.2f} s")
        print("     t   f_s true  f_s hat  sigma  s0hat-s0    NIS  alarm   [mrad]")
        for k in np.nonzero((rr.t >= e["onset"] - 0.1) & (rr.t <= e["end"] + 1.0))[0][::4]:
            print(f"{rr.t[k]:7.2f} {1e3 * sim.f_s[k]:8.1f} {1e3 * fs[k]:8.1f} {1e3 * sfs[k]:6.1f} "
                  f"{1e3 * err[k]:9.1f} {rr.nis[k]:6.1f} {int(act[k]):4d}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--trace", action="store_true")
    mode.add_argument("--calibrate", action="store_true")
    mode.add_argument("--long-hold", action="store_true")
    ap.add_argument("--est", default="ekf_nl_shift")
    ap.add_argument("--det", default="detector_ekf_nl_shift")
    ap.add_argument("--sets", default="3,4")
    ap.add_argument("--set", type=int, default=4, help="--trace: the data set")
    ap.add_argument("--runs", type=int, default=10, help="seeds per set (--calibrate, --long-hold)")
    ap.add_argument("--seed0", type=int, default=shift.CALIBRATION_SEEDS[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    t0 = time.time()
    sets = [int(v) for v in a.sets.split(",")]
    if a.trace:
        _trace(a.est, a.det, a.set, a.seed0, a.duration)
    elif a.calibrate:
        jobs = [(a.est, a.det, s, a.seed0 + i, a.duration, cur)
                for s in sets for i in range(a.runs) for cur in (False, True)]
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(_calibrate_job, jobs))
        for name, m in res:
            print(f"{name}: {1e3 * m:.2f} mrad")
        name, m = max(res, key=lambda r: r[1])
        print(f"max sensor statistic {1e3 * m:.2f} mrad ({name}) over {len(res)} runs x "
              f"{a.duration:g} s; C = 1.1 x max = {1.1e3 * m:.2f} mrad")
    else:
        jobs = [(a.est, a.det, s, a.seed0 + 10 + i) for s in sets for i in range(a.runs)]
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(_long_hold_job, jobs))
        shares = []
        for name, rows, fa in res:
            shares += [r[3] for r in rows]
            print(name, "hold [s], delay [s], clear [s], share alarmed:", rows, "false alarms:", fa)
        print(f"held time alarmed: min {min(shares):.3f}, mean {np.mean(shares):.3f}; runs with a "
              f"false alarm: {sum(1 for r in res if r[2])} of {len(res)}")
    print(f"({time.time() - t0:.0f} s wall)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
