"""Benchmark of continuous operation (issue 15): an estimator + detector on long shift runs.

Generates N continuous-operation runs in memory (:mod:`fdi_ros.sim.shift`: random reference
moves, loads that come and go, intermittent current and sensor faults; default 20 runs ×
300 s alternating data sets 3 and 4, i.e. set-3/4 noise at A = 0.05 and 0.15 rad, on
evaluation seeds from 20000), runs the given estimator and detector through the offline
runner (:func:`fdi_ros.evaluation.runner.run`, the code ``fdi eval`` uses) on all cores,
scores the alarms by episode (:mod:`fdi_ros.evaluation.episodes`, docs/CONTINUOUS.md) and
prints the issue's target table with the targets beside each figure, per data set, and the
same-sign family (assisting loads, negative current faults beside a load; seeds
seed0 + 50000 up) as a separate table. ``--json`` writes every figure and, per run, the
missed episodes and the false-alarm episodes with their labelled causes.

Usage: python bench/continuous.py [--runs 20] [--duration 300] [--estimator ekf_nl]
       [--detector config/detector_ekf_nl.yaml] [--seed0 20000] [--jobs 0] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.evaluation import episodes as ep
from fdi_ros.sim import shift

SAME_SIGN_OFFSET = 50000
FAULT_LABEL = {"actuator_current": "current", "position_sensor": "sensor"}
#: the issue's targets: (key, comparison, current, sensor)
TARGETS = {
    "detection_rate": (">=", 0.99, 0.99),
    "delay_median": ("<=", 0.05, 0.07),
    "delay_p95": ("<=", 0.10, 0.10),
    "clear_max": ("<=", 0.2, 0.2),
    "false_alarm_fraction": ("<=", 0.0005, 0.0005),
    "false_alarm_episodes_per_hour": ("<=", 1.0, 1.0),
}


def _worker(args):
    """Simulate, run and score one scenario; returns its name, set, family and score."""
    scen, est, det, backend, kw = args
    from fdi_ros.bagio.actuator_bag import fault_episodes
    from fdi_ros.evaluation.runner import run
    from fdi_ros.tools.common import load_estimator, load_rules
    import dataclasses
    cfg = load_estimator(est)
    if backend:
        cfg = dataclasses.replace(cfg, backend=backend)
    rules = load_rules(det)
    sc = shift.ShiftScenario.from_dict(scen)
    t0 = time.perf_counter()
    sim = shift.simulate_shift(sc)
    t1 = time.perf_counter()
    rr = run(sim, cfg, rules)
    t2 = time.perf_counter()
    score = ep.score_run(rr.t, rr.active, fault_episodes(sim), moves=sc.moves(), **kw)
    return {"name": sc.name, "set": sc.base_set, "amplitude": sc.amplitude, "family": sc.family,
            "seed": sc.seed, "score": score, "sim_s": t1 - t0, "run_s": t2 - t1,
            "samples": int(len(rr.t))}


def _ok(key, fault, v):
    if key not in TARGETS or v is None:
        return None
    op, cur, sen = TARGETS[key]
    lim = cur if fault == "actuator_current" else sen
    return v >= lim if op == ">=" else v <= lim


def _cell(key, s):
    v = s.get(key)
    if key == "detection_rate":
        return "n/a" if v is None else f"{100 * v:.1f} % ({s['detected']}/{s['episodes']})"
    if key == "false_alarm_fraction":
        return "n/a" if v is None else f"{100 * v:.3f} % ({s['false_alarm_samples']}/{s['fault_free_samples']})"
    if key == "false_alarm_episodes_per_hour":
        return "n/a" if v is None else f"{v:.1f} ({s['false_alarm_episodes']} in {s['hours']:.2f} h)"
    if key == "clear_max":
        txt = "n/a" if v is None else f"{v:.2f} s (p95 {s['clear_p95']:.2f})"
        return txt + (f", {s['not_cleared']} not cleared" if s["not_cleared"] else "")
    return "n/a" if v is None else f"{v:.3f} s"


ROWS = (("episodes detected", "detection_rate", "≥ 99 %", "≥ 99 %"),
        ("delay median", "delay_median", "≤ 0.05 s", "≤ 0.07 s"),
        ("delay p95", "delay_p95", "≤ 0.10 s", "≤ 0.10 s"),
        ("clear time max", "clear_max", "≤ 0.2 s", "≤ 0.2 s"),
        ("false-alarm samples", "false_alarm_fraction", "≤ 0.05 %", "≤ 0.05 %"),
        ("false-alarm episodes / h", "false_alarm_episodes_per_hour", "≤ 1", "≤ 1"))


def table(title: str, summ: dict) -> str:
    """A Markdown table: one row per target, the current and sensor figures with their
    targets and a pass mark (✓ / ✗; '!' if the clear time could not be measured)."""
    cur, sen = summ.get("actuator_current"), summ.get("position_sensor")
    lines = [f"**{title}**", "",
             "| measure | current fault | target | | sensor fault | target | |",
             "|---|---|---|---|---|---|---|"]
    for label, key, tc, ts in ROWS:
        cells = [label]
        for f, s, tgt in (("actuator_current", cur, tc), ("position_sensor", sen, ts)):
            if s is None:
                cells += ["n/a", tgt, ""]
                continue
            ok = _ok(key, f, s.get(key))
            if key == "clear_max" and s["not_cleared"]:
                ok = False
            cells += [_cell(key, s), tgt, "" if ok is None else ("✓" if ok else "✗")]
        lines.append("| " + " | ".join(cells) + " |")
    causes = {f: s["false_alarm_causes"] for f, s in summ.items() if s["false_alarm_causes"]}
    if causes:
        lines.append("")
        lines.append("false-alarm episodes by cause: " + "; ".join(
            f"{FAULT_LABEL.get(f, f)}: " + ", ".join(f"{k} {v}" for k, v in c.items())
            for f, c in causes.items()))
    return "\n".join(lines)


def _run_digest(r):
    out = {"name": r["name"], "seed": r["seed"], "set": r["set"], "family": r["family"]}
    for f, s in r["score"].items():
        out[f] = {"episodes": s["n_episodes"], "detected": s["n_detected"],
                  "missed": [{k: e[k] for k in ("onset", "end", "size", "tags")}
                             for e in s["episodes"] if not e["detected"]],
                  "slow": [{k: e[k] for k in ("onset", "end", "size", "tags", "delay", "clear_time")}
                           for e in s["episodes"] if e["detected"] and (
                               (e["delay"] or 0) > 0.1 or e["cleared"] is False
                               or (e["clear_time"] or 0) > 0.2)],
                  "false_alarm_samples": s["false_alarm_samples"],
                  "false_alarm_episodes": s["false_alarm_episodes"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="main-family runs, alternating the sets (default 20)")
    ap.add_argument("--same-sign-runs", type=int, help="same-sign runs (default: --runs; 0 = none)")
    ap.add_argument("--duration", type=float, default=300.0, help="seconds per run (default 300)")
    ap.add_argument("--sets", default="3,4", help="data sets whose plant, noise, A, F_a, F_s are used")
    ap.add_argument("--estimator", default="ekf_nl", help="preset name or YAML (default ekf_nl)")
    ap.add_argument("--detector", help="detector YAML (default detector_<preset>)")
    ap.add_argument("--backend", choices=("numpy", "numba", "auto"), help="EKF backend (default the preset's)")
    ap.add_argument("--seed0", type=int, default=shift.EVALUATION_SEED0,
                    help=f"first evaluation seed (>= {shift.EVALUATION_SEED0}; default {shift.EVALUATION_SEED0})")
    ap.add_argument("--calibration", action="store_true",
                    help="use calibration seeds instead (10000-19999; --seed0 default 10000)")
    ap.add_argument("--jobs", type=int, default=0, help="processes (default all cores)")
    ap.add_argument("--grace", type=float, default=0.05, help="detection window after a fault's end [s]")
    ap.add_argument("--clear-grace", type=float, default=0.2, help="alarm allowed after a fault's end [s]")
    ap.add_argument("--settle", type=float, default=0.1, help="an alarm has cleared once off this long [s]")
    ap.add_argument("--json", help="write all figures and per-run digests as JSON")
    a = ap.parse_args(argv)
    purpose = "calibration" if a.calibration else "evaluation"
    if a.calibration and a.seed0 == shift.EVALUATION_SEED0:
        a.seed0 = shift.CALIBRATION_SEEDS[0]
    n_same = a.runs if a.same_sign_runs is None else a.same_sign_runs
    try:
        sets = tuple(int(v) for v in a.sets.split(","))
        if a.runs < 0 or n_same < 0 or a.runs + n_same == 0:
            raise ValueError(f"--runs / --same-sign-runs must be >= 0 and not both 0, got {a.runs}, {n_same}")
        main_sc = shift.evaluation_plan(a.runs, a.seed0, sets, a.duration, "main", purpose)
        ss_seed0 = a.seed0 + SAME_SIGN_OFFSET if purpose == "evaluation" else a.seed0 + 5000
        same_sc = shift.evaluation_plan(n_same, ss_seed0, sets, a.duration, "same_sign", purpose)
        from fdi_ros.tools.common import load_estimator, load_rules
        cfg = load_estimator(a.estimator)
        det = a.detector or f"detector_{cfg.preset}"
        load_rules(det)
    except Exception as e:  # bad options or configs: one line, no traceback
        print(f"continuous: error: {e}", file=sys.stderr)
        return 2
    kw = dict(detect_grace=a.grace, clear_grace=a.clear_grace, settle=a.settle)
    jobs = [(s.to_dict(), a.estimator, det, a.backend, kw) for s in main_sc + same_sc]
    n_proc = max(1, min(a.jobs or os.cpu_count() or 1, len(jobs)))
    t0 = time.perf_counter()
    if n_proc > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(n_proc) as pool:
            res = list(pool.imap_unordered(_worker, jobs))
    else:
        res = [_worker(j) for j in jobs]
    wall = time.perf_counter() - t0
    res.sort(key=lambda r: (r["family"], r["seed"]))
    main_r = [r for r in res if r["family"] == "main"]
    same_r = [r for r in res if r["family"] == "same_sign"]
    out = {"estimator": a.estimator, "detector": str(det), "duration_s": a.duration, "sets": sets,
           "purpose": purpose, "scoring": kw, "wall_s": round(wall, 2), "processes": n_proc,
           "sim_cpu_s": round(sum(r["sim_s"] for r in res), 2),
           "run_cpu_s": round(sum(r["run_s"] for r in res), 2), "summary": {}}
    print(f"continuous operation: {a.estimator} + {det}; {len(main_r)} main runs (seeds {a.seed0}.."
          f"{a.seed0 + a.runs - 1}) and {len(same_r)} same-sign runs (seeds {ss_seed0}..{ss_seed0 + n_same - 1}) "
          f"of {a.duration:g} s, sets {','.join(map(str, sets))} ({purpose} seeds)")
    if main_r:
        s = ep.summarize([r["score"] for r in main_r])
        out["summary"]["main"] = s
        print()
        print(table(f"Continuous operation: {len(main_r)} runs × {a.duration:g} s, sets "
                    f"{'/'.join(map(str, sets))} (opposing loads, positive current faults)", s))
        for n in sets:
            rs = [r for r in main_r if r["set"] == n]
            if rs:
                sn = ep.summarize([r["score"] for r in rs])
                out["summary"][f"main_set{n}"] = sn
                print(f"\nset {n} (A = {rs[0]['amplitude']:g} rad, {len(rs)} runs):")
                print(ep.format_summary(sn))
    if same_r:
        s = ep.summarize([r["score"] for r in same_r])
        out["summary"]["same_sign"] = s
        tagged = ep.summarize([r["score"] for r in same_r], select=lambda e: "same_sign" in e["tags"])
        out["summary"]["same_sign_tagged"] = tagged
        print()
        print(table(f"Same-sign family: {len(same_r)} runs × {a.duration:g} s (half the loads assisting, "
                    f"half the current faults negative, most beside a load)", s))
        c = tagged.get("actuator_current")
        if c:
            print(f"\ncurrent episodes whose sign is the overlapping load's (tag same_sign): "
                  f"{_cell('detection_rate', c)} detected, delay median {_cell('delay_median', c)}, "
                  f"p95 {_cell('delay_p95', c)}")
    cpu = out["sim_cpu_s"] + out["run_cpu_s"]
    print(f"\nwall {wall:.1f} s on {n_proc} processes (simulation {out['sim_cpu_s']:.1f} s + estimator/"
          f"detector {out['run_cpu_s']:.1f} s of process time, {sum(r['samples'] for r in res)} samples)")
    out["runs"] = [_run_digest(r) for r in res]
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2, default=lambda v: None if isinstance(v, float) and math.isnan(v) else v)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
