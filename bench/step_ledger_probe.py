"""Probe of a step ledger on f̂_a for continuous operation (issue 15): not shipped, measured.

The idea (docs/CONTINUOUS_DESIGN.md, "A step ledger on a weakly anchored f̂_a"): the EKF-NL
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
import math
from concurrent.futures import ProcessPoolExecutor

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import run
from fdi_ros.sim import shift
from fdi_ros.tools.common import load_estimator, load_rules


class StepLedger:
    """The step ledger of the module docstring, one f̂_a sample at a time."""

    def __init__(self, event=1.0, settle=8, decide=3, tau=0.3, T=0.01, sigma0=0.4, rho=0.1,
                 cost_fault=6.0, cost_load=2.0, cost_overlap=4.0, sigma_split=0.7, direction=1,
                 load_sign=-1, cancel=3, prov_inflate=2.0, histories=8, sigma_sat=0.0, sat_lead=2):
        self.event, self.settle, self.decide, self.tau, self.T = event, settle, decide, tau, T
        self.sigma0, self.rho, self.sigma_split = sigma0, rho, sigma_split
        self.cost_fault, self.cost_load, self.cost_overlap = cost_fault, cost_load, cost_overlap
        self.direction, self.load_sign, self.cancel = direction, load_sign, cancel
        self.prov_inflate, self.histories = prov_inflate, histories
        self.sigma_sat, self.sat_lead = sigma_sat, sat_lead
        self.reset()

    def reset(self):
        self.m = None          # reference level while quiet
        self.ev = None         # the pending event: pre-level m0, samples xs, samples back
        self.hyps = [(0.0, 0.0, 0.0)]   # bookings (cost, L, F), best first
        self.L = self.F = 0.0
        self.sat_age = 10**9     # samples since the embedded current limit was last reached

    def _sig(self, X, infl, extra=0.0):
        return infl * math.hypot(self.sigma0, self.rho * X, extra)

    def _fault_sign(self, d):
        return self.direction == 0 or d * self.direction > 0

    def _load_sign(self, d):
        return self.load_sign == 0 or d * self.load_sign > 0

    def explanations(self, d, L, F, infl=1.0, split=None):
        """(cost, L', F') for every way a step d can follow the booking (L, F)."""
        c, ov = [], self.cost_overlap
        x = split if (split and split > self.sigma_split) else 0.0   # a step across the limit
        if F:
            c.append((((d + F) / self._sig(F, infl, x)) ** 2, L, 0.0))     # the fault ends
        if L:
            c.append((((d + L) / self._sig(L, infl, x)) ** 2, 0.0, F))     # the load goes
        if F and L:
            c.append((((d + L + F) / self._sig(math.hypot(L, F), infl, x)) ** 2, 0.0, 0.0))
        if not F and self._fault_sign(d):
            c.append((self.cost_fault, L, d))                              # a new fault
        if not L and self._load_sign(d):
            c.append((self.cost_load, d, F))                               # a new load
        if L and not F and self._fault_sign(d + L) and abs(d + L) > self.event:
            c.append((self.cost_fault + ov, 0.0, d + L))                   # removal and a fault
        if F and not L and self._load_sign(d + F) and abs(d + F) > self.event:
            c.append((self.cost_load + ov, d + F, 0.0))                    # fault end and a load
        if L and self._load_sign(d):
            c.append((self.cost_load + ov, L + d, F))                      # a second load
            c.append((self.cost_load + ov, d, F))                          # the booked one had gone
        if F and self._fault_sign(d):
            c.append((self.cost_fault + ov, L, F + d))                     # the fault grows
            c.append((self.cost_fault + ov, L, d))                         # the booked one had gone
        c.append(((d / (split or self.sigma_split)) ** 2, L, F))           # a re-split of the level
        return c

    def _split(self, ev):
        """The re-split spread of an event: sigma_sat if the embedded model reached its
        current limit in it (f_a is not observable through a clipped current), else sigma_split."""
        return self.sigma_sat if (ev["sat"] and self.sigma_sat > 0) else self.sigma_split

    def update(self, x: float, sat: bool = False) -> float:
        self.sat_age = 0 if sat else self.sat_age + 1
        if self.m is None:
            self.m = x
            return self.F
        if self.ev is None:
            if abs(x - self.m) <= self.event:
                self.m += min(1.0, self.T / self.tau) * (x - self.m)
                return self.F
            self.ev = {"m0": self.m, "xs": [], "back": 0, "sat": self.sat_age <= self.sat_lead}
        ev = self.ev
        ev["xs"].append(x)
        ev["sat"] = ev["sat"] or sat
        xs, m0 = ev["xs"], ev["m0"]
        ev["back"] = ev["back"] + 1 if abs(x - m0) < self.event / 2 else 0
        if ev["back"] >= self.cancel:                      # a transient, not a step
            self.ev, self.m = None, float(np.mean(xs[-self.cancel:]))
            return self.F
        if len(xs) < self.settle:
            if len(xs) < self.decide:
                return self.F
            d = float(np.median(xs[1:])) - m0
            return min(self.explanations(d, self.L, self.F, self.prov_inflate, self._split(ev)))[2]
        d = float(np.median(xs[2:])) - m0
        new = sorted((h + c, L1, F1) for h, L0, F0 in self.hyps
                     for c, L1, F1 in self.explanations(d, L0, F0, 1.0, self._split(ev)))
        keep, seen = [], set()
        for h in new:
            key = (round(h[1] * 2), round(h[2] * 2))
            if key not in seen:
                seen.add(key)
                keep.append(h)
            if len(keep) >= self.histories:
                break
        best = keep[0][0]
        self.hyps = [(h - best, L1, F1) for h, L1, F1 in keep]
        _, self.L, self.F = self.hyps[0]
        self.m, self.ev = float(np.median(xs[-4:])), None
        return self.F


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
    setn, seed, decay, purpose, kw, C, faultfree = a
    opts = dict(purpose=purpose)
    if faultfree:
        opts.update(n_current=(0, 0), n_sensor=(0, 0))
    sc = shift.draw(setn, seed, 300.0, **opts)
    if faultfree:
        sc = dataclasses.replace(sc, episodes=tuple(e for e in sc.episodes if e.kind == "load"))
    cfg = load_estimator("ekf_nl_shift")
    cfg = dataclasses.replace(cfg, theta_decay=(decay, cfg.theta_decay[1]))
    rr = run(shift.simulate_shift(sc), cfg, load_rules("detector_ekf_nl_shift"))
    if faultfree == "levels":
        return _levels(rr.t, rr.series("f_a")[0], sc)
    led = StepLedger(**kw)
    q = cfg.plant_params() if hasattr(cfg, "plant_params") else None
    Kr, taui, imax = 0.1, 0.03, 10.0
    fa = rr.series("f_a")[0]
    demand = Kr * (rr.series("n_f")[0] - rr.series("n_m")[0] + rr.series("i2")[0] / taui) + np.maximum(fa, 0.0)
    sat = np.abs(demand) > imax - 1.0
    st = np.array([led.update(float(x), bool(s)) for x, s in zip(fa, sat)])
    if faultfree:
        return float(st[rr.t > 0.5].max())
    act = {"actuator_current": st > C, "position_sensor": rr.active["position_sensor"]}
    return E.score_run(rr.t, act, sc.fault_episodes(), sc.moves())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="runs per set (sets 3 and 4)")
    ap.add_argument("--evaluation", action="store_true", help="evaluation seeds 20000+")
    ap.add_argument("--decay", type=float, default=0.002, help="f_a decay per sample")
    ap.add_argument("--ledger", default="{}", help="StepLedger keywords (JSON)")
    ap.add_argument("--C", type=float, default=1.0, help="alarm: open fault F > C [A]")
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
        mx = list(ex.map(_job, [j + (True,) for j in jobs]))
        res = list(ex.map(_job, [j + (False,) for j in jobs]))
    print(f"{purpose} seeds, {a.runs} runs x 300 s per set, decay {a.decay:g}, ledger {kw}, C {a.C:g} A")
    print("largest statistic of the fault-free twins, per run:", np.round(mx, 2).tolist())
    print(E.format_summary(E.summarize(res)))


if __name__ == "__main__":
    main()
