"""The ``steps`` rule: decisions on the steps of a fault parameter, booked against open loads.

In continuous operation the level of f̂_a is not a fault's signature: only the sum of the
current fault and the load (current-equivalent) is observable, and the split between f̂_a and
the velocity integrator wanders (ACTUATOR.md, last section). Its *steps* are measured to a few
tenths of an ampere. This rule follows f̂_a through its steps and keeps a small set of
*bookings*: which load L and which fault F are open, each as the step of θ̂ it made.

* **Events.** An event starts when θ̂ leaves its reference level m (an exponential average
  with time constant ``tau`` while quiet) by more than ``event``; it is a transient, and
  cancelled, if θ̂ comes back within event/2 for ``CANCEL`` samples; it settles after
  ``SETTLE`` samples with the step d = m' − m, m' = the median of its last 4 samples, which
  becomes the new reference: every change of the reference is explained (a second change
  within the event, such as a fault that ends just after a load goes, is part of d).
* **Explanations** of a settled step d after a booking (L, F), each with a cost (a negative
  log-likelihood, χ² units): the end of the open fault, ((d + F)/σ(F))², σ(X) =
  √(size_sigma² + (size_rel·X)²); the removal of the open load, ((d + L)/σ(L))²; both; a new
  fault of sign ``direction``, ``cost_fault``; a new load of sign ``load_sign``,
  ``cost_load``; a removal or fault end with a new one at once, a second load or a larger
  fault, or one that replaces the booked one unseen (these plus ``cost_overlap``); or a
  re-split of the level, (d/sigma_split)².
* **Bookings.** The ``HISTORIES`` cheapest are kept after each settled step (multiple
  hypotheses), so a label that a later step contradicts is revised.
* **The current limit.** While the embedded model's drive demand
  ``Kr·(n_f − n_m + i2/τi) + max(f_a, 0)`` (``sat_demand`` = [Kr, τi, limit]) is at the
  limit, f_a is not observable through the clipped current and the filter re-splits f̂_a
  and i2. A step that starts within ``SAT_LEAD`` samples of such a sample is then a re-split
  with spread ``sigma_sat``, and its known-size explanations get that spread too.
* **Open items end, or stay.** Every open load and fault costs ``cost_open`` per second in
  each booking, so between steps a booking that keeps more open than another explaining
  the same steps falls behind it, and a wrongly booked fault does not latch. That cost
  stops at ``cost_fault``: time alone is never worth more than one new fault, because some
  loads are held for minutes and some faults persist until repaired. Ageing overturns only
  a booking whose lead is smaller than that, so a load held long, or a fault that
  persists, is not overtaken by a one-off misreading of its onset (a re-split), and its
  removal or end is still explained by it.
* **Early decision.** From ``DECIDE`` samples into an event every booking is extended with the
  provisional step, the latest sample (with the settled spreads), and the cheapest extension
  decides, so an alarm can start 3–4 samples after the onset and clear as
  soon after the end.

The statistic is the open fault of the best booking, ``direction``·F, in θ's unit; the rule
alarms above C. ``evidence`` is the cost of the best booking without an open fault minus that
of the best with one (> 0: a fault is the better explanation). ROS-free.
"""
from __future__ import annotations

import math
from statistics import median

SETTLE = 8          # samples after an event's start at which its step is settled
DECIDE = 3          # samples after which a pending step is decided provisionally
CANCEL = 3          # samples back within event/2 that make an event a transient
HISTORIES = 8       # bookings kept
SAT_LEAD = 2        # samples a limit sample may precede an event and still mark it
#: the estimates the drive demand of ``sat_demand`` is computed from
DEMAND_ESTIMATES = ("n_f", "n_m", "i2")
#: the rule's own settings (besides C, tau, direction and the persistence counts)
SETTINGS = ("event", "size_sigma", "size_rel", "sigma_split", "sigma_sat", "cost_fault",
            "cost_load", "cost_overlap", "cost_open", "load_sign", "sat_demand")


class StepLedger:
    """The per-fault state of the ``steps`` rule; settings are read from the rule at each
    sample, so a live change applies from the next one."""

    def __init__(self):
        self.m = None                  # reference level while quiet
        self.ev = None                 # pending event: m0, samples, back count, limit flag
        # bookings (cost, L, F, uL, uF, aL, aF), cheapest first; aL, aF: ages [s] of the
        # open load and fault
        self.hyps = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
        self.sat_age = 1 << 30         # samples since the embedded limit was last reached
        self.t_last = None
        self.evidence = 0.0

    @property
    def load(self) -> float:
        return self.hyps[0][1]

    @property
    def fault(self) -> float:
        return self.hyps[0][2]

    # ------------------------------------------------------------ explanations
    @staticmethod
    def explanations(r, d, book, sat=False):
        """(cost, L', F', uL', uF', aL', aF') for every way the step d can follow the booking
        ``book`` = (L, F, uL, uF, aL, aF) under the rule settings r (module docstring). uL,
        uF: the extra spread of a booked size that was measured across the current limit;
        aL, aF: the ages of the open load and fault (a new item starts at 0)."""
        return [c + ((ab[0] if c[1] else 0.0), (ab[1] if c[2] else 0.0))
                for c, ab in StepLedger._explain(r, d, book[:4], sat, book[4:6])]

    @staticmethod
    def _explain(r, d, book, sat, ages):
        """(explanation (cost, L', F', uL', uF'), (age of L', age of F') if kept)."""
        L, F, uL, uF = book
        aL, aF = ages
        extra = r.sigma_sat if sat else 0.0

        def sig(X, u):
            return math.hypot(r.size_sigma, r.size_rel * X, extra, u)

        def fault_sign(v):
            return r.direction == 0 or v * r.direction > 0

        def load_sign(v):
            return r.load_sign == 0 or v * r.load_sign > 0

        c, ov, e = [], r.cost_overlap, extra
        old, new = (aL, aF), (0.0, 0.0)
        if F:
            c.append(((((d + F) / sig(F, uF)) ** 2, L, 0.0, uL, 0.0), old))     # the fault ends
        if L:
            c.append(((((d + L) / sig(L, uL)) ** 2, 0.0, F, 0.0, uF), old))     # the load goes
        if F and L:
            c.append(((((d + L + F) / sig(math.hypot(L, F), math.hypot(uL, uF))) ** 2,
                       0.0, 0.0, 0.0, 0.0), old))                                 # both
        if not F and fault_sign(d):
            c.append(((r.cost_fault, L, d, uL, e), (aL, 0.0)))                   # a new fault
        if not L and load_sign(d):
            c.append(((r.cost_load, d, F, e, uF), (0.0, aF)))                    # a new load
        if L and not F and fault_sign(d + L) and abs(d + L) > r.event:
            c.append(((r.cost_fault + ov, 0.0, d + L, 0.0, math.hypot(uL, e)), new))  # removal and a fault
        if F and not L and load_sign(d + F) and abs(d + F) > r.event:
            c.append(((r.cost_load + ov, d + F, 0.0, math.hypot(uF, e), 0.0), new))  # fault end and a load
        if L and load_sign(d):
            c.append(((r.cost_load + ov, L + d, F, math.hypot(uL, e), uF), old))  # a second load
            c.append(((r.cost_load + ov, d, F, e, uF), (0.0, aF)))              # the booked one had gone
        if F and fault_sign(d):
            c.append(((r.cost_fault + ov, L, F + d, uL, math.hypot(uF, e)), old))  # a larger fault
            c.append(((r.cost_fault + ov, L, d, uL, e), (aL, 0.0)))             # the booked one had gone
        split = r.sigma_sat if (sat and r.sigma_sat > r.sigma_split) else r.sigma_split
        c.append((((d / split) ** 2, L, F, uL, uF), old))                         # a re-split of the level
        return c

    # ------------------------------------------------------------ ageing
    def _age(self, r, dt: float) -> None:
        """Open loads and faults end at some rate: a booking that keeps more open than the
        data need, or keeps it open longer, falls behind its alternatives. An item open for
        a seconds has cost min(cost_open·a, cost_fault) in all (inline: this runs at every
        sample)."""
        c, cap = r.cost_open, r.cost_fault
        hy = []
        for cost, L, F, uL, uF, aL, aF in self.hyps:
            if L:
                if c > 0 and c * aL < cap:
                    cost += min(c * (aL + dt), cap) - c * aL
                aL += dt
            if F:
                if c > 0 and c * aF < cap:
                    cost += min(c * (aF + dt), cap) - c * aF
                aF += dt
            hy.append((cost, L, F, uL, uF, aL, aF))
        if len(hy) > 1:
            hy.sort()
            c0 = hy[0][0]
            if c0:
                hy = [(h[0] - c0,) + h[1:] for h in hy]
        self.hyps = hy

    # ------------------------------------------------------------ one sample
    def update(self, r, t: float, x: float, sat: bool) -> float:
        """One estimate θ̂ = x at time t (``sat``: the embedded model is at its current
        limit); returns the open fault F of the best booking (provisional while a step is
        pending)."""
        t, x, sat = float(t), float(x), bool(sat)     # numpy scalars in: Python arithmetic
        self.sat_age = 0 if sat else self.sat_age + 1
        dt = 0.0 if self.t_last is None else max(0.0, t - self.t_last)
        self.t_last = t
        if dt > 0:
            self._age(r, dt)
        if self.m is None:
            self.m = x
            return self.fault
        if self.ev is None:
            if abs(x - self.m) <= r.event:
                if r.tau > 0:
                    self.m += min(1.0, dt / r.tau) * (x - self.m)
                return self.fault
            self.ev = {"m0": self.m, "xs": [], "back": 0, "sat": self.sat_age <= SAT_LEAD}
        ev = self.ev
        ev["xs"].append(x)
        ev["sat"] = ev["sat"] or sat
        xs, m0 = ev["xs"], ev["m0"]
        ev["back"] = ev["back"] + 1 if abs(x - m0) < r.event / 2 else 0
        if ev["back"] >= CANCEL:                                  # a transient, not a step
            self.ev, self.m = None, sum(xs[-CANCEL:]) / CANCEL
            return self.fault
        if len(xs) < SETTLE:
            if len(xs) < DECIDE:
                return self.fault
            d = xs[-1] - m0                      # the filter converges: the latest is nearest
            return min((h[0] + e[0],) + e[1:] for h in self.hyps
                       for e in self.explanations(r, d, h[1:], ev["sat"]))[2]
        level = median(xs[-4:])      # the new reference: the step is its change, all of it
        d = level - m0
        new = sorted((h[0] + e[0],) + e[1:] for h in self.hyps
                     for e in self.explanations(r, d, h[1:], ev["sat"]))
        keep, seen = [], set()
        for h in new:
            key = (round(h[1] * 2), round(h[2] * 2))
            if key not in seen:
                seen.add(key)
                keep.append(h)
                if len(keep) >= HISTORIES:
                    break
        best = keep[0][0]
        self.hyps = [(h[0] - best,) + h[1:] for h in keep]
        without = min((h[0] for h in self.hyps if not h[2]), default=1e3)
        with_f = min((h[0] for h in self.hyps if h[2]), default=1e3)
        self.evidence = max(-1e3, min(1e3, without - with_f))
        self.m, self.ev = level, None
        return self.fault


def demand_at_limit(r, estimates: dict) -> bool:
    """Whether the embedded model's drive demand ``Kr·(n_f − n_m + i2/τi) + max(f_a, 0)``
    (``r.sat_demand`` = [Kr, τi, limit]) is at or beyond the limit; False without the setting
    or the estimates."""
    if len(r.sat_demand) != 3:
        return False
    kr, taui, lim = r.sat_demand
    try:
        nf, nm, i2 = (estimates[k][0] for k in DEMAND_ESTIMATES)
    except KeyError:
        return False
    fa = estimates.get(r.param, (0.0, 0.0))[0]
    v = kr * (nf - nm + i2 / taui) + max(fa, 0.0)
    return math.isfinite(v) and abs(v) >= lim
