"""Decision rules on several estimates or on the innovations, for the rotor's faults.

The seed's rules (:mod:`fdi_ros.detection.detector`) watch one estimated parameter each.
The rotor needs two more, in the same C·σ style and with the same persistence/warm-up/level
logic:

- ``vector``: a change of a parameter *vector* — the unbalance θ = [θ_c, θ_s] — decided on
  both normalised components jointly: ``‖z‖ = √(Σ (θ̂_i/σ_i)²) > C``. Under no fault, with
  uncorrelated components, ‖z‖² is χ²(n); the rotor's θ_c–θ_s posterior correlation was
  measured ≤ 0.002, so the off-diagonal covariance (not carried by ``fdi/estimate``) is
  neglected. The status reports ``estimate`` = ‖θ̂‖ and ``sigma`` = the RMS of the σ_i, so
  ``C·sigma`` is the alarm bound on the magnitude when the σ_i are equal (they are, to
  < 1 %, for the rotating unbalance). A component with σ = 0 (pinned on an estimator bound)
  and a non-zero estimate counts as an infinite exceedance. The bearing rule is the same
  vector rule on the bearing-stiffness parameters ``kb_n2, kb_n10`` of the augmented filter.
- ``nis``: an innovation test — the mean NIS over the last ``window`` samples above C. It
  detects what no estimated parameter explains: for the rotor, the bearing stiffness drop
  (the unbalance filter's one-step predictions get worse when the bearing changes). C is
  calibrated on fault-free runs like every other threshold (``fdi rotor calibrate``), not
  taken from the χ² band: the shipped rotor bags are noise-free, so the fault-free NIS is
  far below its nominal χ²(n_y) mean.
- ``inhibit: [faults]`` (both rules): isolation by priority — no alarm can *start* while
  one of the listed faults (decided earlier in the ``faults`` list) is in alarm or above its
  WARN level at this sample; an alarm already raised is kept.

Unlike the seed's rules, WARN is not shown during the warm-up either (the start-up NIS is
far above a threshold calibrated on the settled filter). An unbalance change also
  raises the NIS until θ̂ has moved, so the bearing (NIS) rule is inhibited by the unbalance
  rule.

:func:`detector_from_dict` builds a :class:`CompositeDetector` when a configuration uses
these rules and the plain :class:`~fdi_ros.detection.detector.Detector` otherwise (so the
actuator configurations are untouched). Statuses are the same :class:`FaultStatus` records.
ROS-free; the detector node wraps it.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..params import JOINT_RULE, names
from .detector import ERROR, OK, WARN, Detector, DetectorConfigError, FaultRule, FaultStatus, persist, setting_number

JOINT_RULES = ("vector", "nis")


@dataclass
class JointRule:
    fault: str
    label: str
    rule: str                  # vector | nis
    params: tuple = ()         # vector: the estimated parameters
    unit: str = ""
    C: float = 5.0
    window: int = 20           # nis: samples averaged
    on_count: int = 1
    off_count: int = 1
    warn_fraction: float = 0.8
    warmup: float = 0.1
    inhibit: tuple = ()
    h: float = math.nan        # (interface of FaultRule: no CUSUM level)
    nis_gate: float = 0.0

    @property
    def param(self) -> str:
        return ",".join(self.params) if self.rule == "vector" else "nis"

    @classmethod
    def from_dict(cls, fault: str, d: dict) -> "JointRule":
        d = dict(d)
        rule = d.get("rule")
        unknown = sorted(set(d) - names(JOINT_RULE))   # the one schema (fdi_ros.params)
        if unknown:
            raise DetectorConfigError(f"{fault}: unknown setting(s) {unknown} for rule {rule!r}")
        if "C" not in d:
            raise DetectorConfigError(f"{fault}.C: threshold missing (run 'fdi rotor calibrate')")
        params = d.get("param", [])
        if isinstance(params, str):
            params = [p.strip() for p in params.split(",") if p.strip()]
        if rule == "vector":
            if not isinstance(params, (list, tuple)) or len(params) < 2 or \
                    not all(isinstance(p, str) and p for p in params) or len(set(params)) != len(params):
                raise DetectorConfigError(f"{fault}.param: the vector rule needs a list of >= 2 "
                                          f"distinct parameter names, got {d.get('param')!r}")
        else:
            params = []

        def num(name, lo, default, integer=False):
            return setting_number(fault, d, name, lo, default, integer)

        inhibit = d.get("inhibit", [])
        if isinstance(inhibit, str):
            inhibit = [inhibit]
        if not isinstance(inhibit, (list, tuple)) or not all(isinstance(x, str) and x for x in inhibit):
            raise DetectorConfigError(f"{fault}.inhibit: expected a list of fault names, got {inhibit!r}")
        return cls(fault=fault, label=str(d.get("label", fault.replace("_", " "))), rule=rule,
                   params=tuple(params), unit=str(d.get("unit", "")), C=num("C", 0.0, 5.0),
                   window=num("window", 1, 20, True), on_count=num("on_count", 1, 1, True),
                   off_count=num("off_count", 1, 1, True),
                   warn_fraction=num("warn_fraction", 0.0, 0.8), warmup=num("warmup", 0.0, 0.1),
                   inhibit=tuple(inhibit))


@dataclass
class _JState:
    active: bool = False
    on_run: int = 0
    off_run: int = 0
    onset: float | None = None
    t_first: float | None = None
    win: deque | None = None


class CompositeDetector:
    """Seed rules (delegated to :class:`Detector`) and joint rules, in configuration order."""

    def __init__(self, rules):
        if not rules:
            raise DetectorConfigError("no faults configured")
        self.rules = list(rules)
        seen = set()
        for r in self.rules:
            if r.fault in seen:
                raise DetectorConfigError(f"faults: {r.fault!r} listed twice")
            for f in getattr(r, "inhibit", ()):
                if f not in seen:
                    raise DetectorConfigError(f"{r.fault}.inhibit: {f!r} must be a fault listed "
                                              f"before {r.fault!r}")
            seen.add(r.fault)
        plain = [r for r in self.rules if isinstance(r, FaultRule)]
        self._plain = Detector(plain) if plain else None
        self.reset()

    def reset(self) -> None:
        if self._plain is not None:
            self._plain.reset()
        self._st = {r.fault: _JState(win=deque(maxlen=r.window))
                    for r in self.rules if isinstance(r, JointRule)}

    def step(self, t: float, estimates: dict, nis: float | None = None) -> list[FaultStatus]:
        plain = {s.fault: s for s in self._plain.step(t, estimates, nis)} if self._plain else {}
        done: dict = {}
        out = []
        for r in self.rules:
            s = plain.get(r.fault) if isinstance(r, FaultRule) else self._joint(r, t, estimates, nis, done)
            done[r.fault] = s
            out.append(s)
        return out

    def _joint(self, r: JointRule, t, estimates, nis, done) -> FaultStatus:
        st = self._st[r.fault]
        if r.rule == "vector":
            vals = [estimates.get(p, (math.nan, math.nan)) for p in r.params]
            if not all(math.isfinite(m) and math.isfinite(s) and s >= 0 for m, s in vals):
                return FaultStatus(r.fault, r.label, r.param, ERROR, st.active, math.nan, math.nan,
                                   math.nan, r.C, st.onset, f"no valid estimate of {r.param}", t)
            # σ = 0: the estimate sits on a bound of the estimator (projection, a perfect
            # "measurement" θ = bound): a non-zero estimate there is beyond any threshold
            stat = math.sqrt(sum((m / s) ** 2 if s > 0 else (0.0 if m == 0 else math.inf)
                                 for m, s in vals))
            est = math.sqrt(sum(m * m for m, _ in vals))
            sigma = math.sqrt(sum(s * s for _, s in vals) / len(vals))
            full = True
        else:
            if nis is None or not math.isfinite(nis):
                return FaultStatus(r.fault, r.label, r.param, ERROR, st.active, math.nan, math.nan,
                                   math.nan, r.C, st.onset, "no valid NIS", t)
            st.win.append(float(nis))
            stat = est = sum(st.win) / len(st.win)
            sigma = math.nan
            full = len(st.win) == r.window
        thr = r.C
        if st.t_first is None:
            st.t_first = t
        exceed = full and stat > thr and (t - st.t_first) >= r.warmup
        by = [f for f in r.inhibit if done[f] is not None and
              (done[f].active or done[f].level in (WARN, ERROR))]
        blocked = bool(by) and not st.active
        persist(st, exceed, blocked, r.on_count, r.off_count, t)
        what = "NIS mean" if r.rule == "nis" else f"|{r.param}|/σ"
        if st.active:
            level = ERROR
            msg = (f"{r.label} fault detected since t={st.onset:.3f} s: {what} "
                   f"{stat:.3g} > {thr:.3g}")
        elif stat > r.warn_fraction * thr and (t - st.t_first) >= r.warmup:
            level = WARN
            msg = (f"{r.label}: {what} {stat:.3g} above the threshold, attributed to "
                   f"{', '.join(by)}" if blocked and exceed else
                   f"{r.label} approaching fault threshold ({stat:.3g} of {thr:.3g})")
        else:
            level = OK
            msg = f"{r.label} OK"
        return FaultStatus(r.fault, r.label, r.param, level, st.active, est, sigma, stat, thr,
                           st.onset, msg, t, bool(blocked and exceed))


def rules_from_params(d: dict) -> list:
    """Like :func:`fdi_ros.detection.detector.rules_from_params`, with the joint rules."""
    from ..estimation.config import _unflatten

    d = _unflatten(dict(d))
    faults = d.get("faults")
    if isinstance(faults, str) or not isinstance(faults, (list, tuple)) or not faults:
        raise DetectorConfigError(f"faults: expected a non-empty list of fault names, got {faults!r}")
    rules = []
    for f in faults:
        sec = d.get(f)
        if not isinstance(sec, dict):
            raise DetectorConfigError(f"{f}: settings missing (expected '{f}.C' etc.)")
        rules.append(JointRule.from_dict(f, sec) if sec.get("rule") in JOINT_RULES
                     else FaultRule.from_dict(f, sec))
    return rules


def uses_joint_rules(d: dict) -> bool:
    from ..estimation.config import _unflatten

    d = _unflatten(dict(d))
    faults = d.get("faults")
    if not isinstance(faults, (list, tuple)):
        return False
    return any(isinstance(d.get(f), dict) and d[f].get("rule") in JOINT_RULES for f in faults)


def detector_from_dict(d: dict):
    """:class:`CompositeDetector` if ``d`` uses a joint rule, else the plain :class:`Detector`."""
    if uses_joint_rules(d):
        return CompositeDetector(rules_from_params(d))
    return Detector.from_dict(d)
