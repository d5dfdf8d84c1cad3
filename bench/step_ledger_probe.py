"""Probe of the ``steps`` rule on f̂_a for continuous operation (issue 15).

It runs the shipped rule (:mod:`fdi_ros.detection.steps`, the actuator current of
``config/detector_ekf_nl_shift.yaml``) with settings overridden by ``--ledger`` (JSON, rule
settings) and ``--C``, on the shift preset's filter with the f_a decay ``--decay``. The
design (docs/CONTINUOUS_DESIGN.md, "A step ledger on a weakly anchored f̂_a"; the figures
there came from this probe's first, stand-alone version of the rule): the EKF-NL
with a weak f_a decay (``--decay``, default 0.002 per sample: a 5 s time constant, against
the seed's 0.02 and the shift preset's 0) keeps the unobservable f_a / i2 split from
wandering by several amperes over a long run, while a load of a few seconds stays mostly in
f̂_a. The detector then decides on *steps* of f̂_a, not on its level:

* an event starts when f̂_a leaves its reference level m (an EWMA with ``tau`` while quiet)
  by more than ``event`` A; it is cancelled if f̂_a comes back within event/2 for
  ``cancel`` samples (a transient), and settles after ``settle`` samples with the step
  d = median(f̂_a over samples 3…settle) − m;
* every settled step is explained, in each of up to ``histories`` bookings (the open load L
  and the open fault F, as steps of f̂_a), by the end of the open fault (cost
  ((d + F)/σ(F))², σ(X) = √(σ0² + (ρX)²)), the removal of the open load, both, a new fault
  (``cost_fault``; sign ``direction``), a new load (``cost_load``; sign ``load_sign``), a
  removal or fault end with a new one at once or a second load / a growing fault (those
  plus ``cost_overlap``), or a re-split of the level ((d/σ_split)²). The cheapest bookings
  are kept, so a label that a later step contradicts is revised;
* between ``decide`` and ``settle`` samples into an event the best booking is extended with
  the provisional step (its known-size costs with σ × ``prov_inflate``), so an alarm can
  start 3–4 samples after the onset;
* the statistic is the open fault F of the best booking [A]; the alarm is F > C.

The shipped rule adds the current limit, the cost of open items and the size spread across
the limit (docs/CONTINUOUS_DESIGN.md, "The steps rule").

``--levels`` instead measures what the anchor buys, on the fault-free twins: the level of f̂_a
5–30 samples after each isolated load (no other load within 0.35 s before or 0.3 s after
it) minus the level 2–32 samples before its onset, and across every isolated reference move
(no load step within 0.7 s), as |shift| percentiles per set.

Runs shift runs (sets 3 and 4, calibration seeds 10000+ or ``--evaluation`` 20000+): first
the fault-free twins (the largest statistic per run: the seed's calibration rule), then the
runs with faults, scored by :mod:`fdi_ros.evaluation.episodes`.

    .venv/bin/python bench/step_ledger_probe.py --runs 4
    .venv/bin/python bench/step_ledger_probe.py --runs 10 --evaluation --ledger '{"sigma_split": 0.9}'
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import run
from fdi_ros.sim import shift
from fdi_ros.tools.common import load_estimator, load_rules


def _levels(t, fa, sc):
    """(kind, |level after − level before|) of the isolated episodes and moves (docstring)."""
    med = lambda a, b: float(np.median(fa[a:b]))  # noqa: E731
    eps = [e for e in sc.episodes if e.kind != "position_sensor"]
    times = np.array(sorted([e.onset for e in eps] + [e.end for e in eps]))
    out = []
    for e in eps:
        if ((times > e.onset - 0.35) & (times < e.end + 0.3)).sum() > 2:
            continue
        k0, k1 = int(round(e.onset / sc.T)), int(round(e.end / sc.T))
        out.append((e.kind, abs(med(k1 + 5, k1 + 30) - med(k0 - 32, k0 - 2))))
    for m in sc.moves():
        k = int(round(m / sc.T))
        if not np.any(np.abs(times - m) < 0.7) and 40 <= k <= len(t) - 40:
            out.append(("move", abs(med(k + 10, k + 35) - med(k - 30, k - 2))))
    return out


def _job(a):
    setn, seed, decay, purpose, kw, C, mode = a        # mode: score | faultfree | levels
    faultfree = mode != "score"
    opts = dict(purpose=purpose)
    if faultfree:
        opts.update(n_current=(0, 0), n_sensor=(0, 0))
    sc = shift.draw(setn, seed, 300.0, **opts)
    if faultfree:
        sc = dataclasses.replace(sc, episodes=tuple(e for e in sc.episodes if e.kind == "load"))
    cfg = load_estimator("ekf_nl_shift")
    cfg = dataclasses.replace(cfg, theta_decay=(decay, cfg.theta_decay[1]))
    rules = load_rules("detector_ekf_nl_shift")
    rules = [dataclasses.replace(r, C=C, **kw) if r.fault == "actuator_current" else r for r in rules]
    rr = run(shift.simulate_shift(sc), cfg, rules)
    if mode == "levels":
        return _levels(rr.t, rr.series("f_a")[0], sc)
    if faultfree:
        return float(np.nanmax(rr.stat["actuator_current"][rr.t > 0.5]))
    return E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="runs per set (sets 3 and 4)")
    ap.add_argument("--evaluation", action="store_true", help="evaluation seeds 20000+")
    ap.add_argument("--decay", type=float, default=0.002, help="f_a decay per sample")
    ap.add_argument("--ledger", default="{}", help="steps rule settings to override (JSON)")
    ap.add_argument("--C", type=float, default=1.0, help="alarm: booked open fault F > C [A]")
    ap.add_argument("--levels", action="store_true", help="measure the level shifts (docstring)")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    purpose = "evaluation" if a.evaluation else "calibration"
    s0 = 20000 if a.evaluation else 10000
    kw = json.loads(a.ledger)
    jobs = [(s, s0 + i, a.decay, purpose, kw, a.C) for s in (3, 4) for i in range(a.runs)]
    if a.levels:
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(_job, [j + ("levels",) for j in jobs]))
        print(f"{purpose} seeds, {a.runs} runs x 300 s per set, decay {a.decay:g}: |level shift| [A]")
        for kind in ("load", "move"):
            for i, setn in enumerate((3, 4)):
                v = np.array([x for r in res[i * a.runs:(i + 1) * a.runs] for k, x in r if k == kind])
                if v.size:
                    p50, p90, p99 = np.percentile(v, [50, 90, 99])
                    print(f"  {kind:17s} set {setn}  n={v.size:4d}  p50 {p50:.2f}  p90 {p90:.2f}  "
                          f"p99 {p99:.2f}  max {v.max():.2f}")
        return
    with ProcessPoolExecutor(a.jobs) as ex:
        mx = list(ex.map(_job, [j + ("faultfree",) for j in jobs]))
        res = list(ex.map(_job, [j + ("score",) for j in jobs]))
    print(f"{purpose} seeds, {a.runs} runs x 300 s per set, decay {a.decay:g}, ledger {kw}, C {a.C:g} A")
    print("largest statistic of the fault-free twins, per run:", np.round(mx, 2).tolist())
    print(E.format_summary(E.summarize(res)))


if __name__ == "__main__":
    main()
