"""Fault decision logic on EKF parameter estimates: the seed's C·σ rule and stronger rules.

Each monitored fault watches one estimated parameter θ_i (``f_a`` for the actuator
current, ``f_s`` for the position sensor) through its normalised estimate
``z_i = θ̂_i / σ_i``. Rules:

- ``threshold`` (the seed's): alarm while ``|θ̂_i| > C_i·σ_i``.
- ``cusum``: a CUSUM on z_i (two-sided, or one-sided with ``direction``) with drift ``k`` and decision level ``h``; the alarm
  holds while the statistic stays above ``h`` (a change detector that answers the seed's
  call for "more sophisticated decision logic": it accumulates small persistent evidence
  and ignores single-sample excursions).
- ``rebase`` (NIS-aware change detection): alarm while ``|θ̂_i − b_i| > C_i·σ_i`` where the
  baseline b_i follows θ̂_i slowly (time constant ``tau``; frozen while an alarm is raised)
  and is re-set to θ̂_i for ``hold`` samples whenever the NIS exceeds ``nis_gate``. A change
  the estimator's fault model could not explain (an unmodelled load step, a reference step
  into saturation: NIS far above its χ² band) is absorbed into the baseline instead of
  raising an alarm; a fault that the model explains (moderate NIS) is not.
- ``load_baseline`` (load-aware level test, in the parameter's own units): alarm while
  ``direction·(θ̂_i − b_i) > C_i``. The baseline b_i follows θ̂_i slowly (time constant
  ``tau``) while no load is believed present, and is frozen while an alarm is raised. A load
  is believed present from the sample where ``direction·(θ̂_i − b_i) < −load_margin`` until
  it rises back above ``−load_clear·load_margin``; meanwhile b_i is frozen and the statistic
  is 0. Why: in the EKF-NL without a load state, the usual load (Q_l > 0) drives f̂_a to
  about −Q_l/(N·Kq), and its *removal* is a positive step of f̂_a exactly like a current
  fault's onset. The pre-load baseline tells them apart: the load's removal returns f̂_a to
  b, a current fault moves it above b by F_a. The decision is in amperes because σ(f_a)
  (≈ 1 A, the velocity integrator's uncertainty) is as large as the faults; the
  fault-free spread of f̂_a − b is smaller (C ≈ 0.9 A calibrated, README).
- ``level`` (the seed's test in the parameter's own units): alarm while ``|θ̂_i − b_i| > C_i``
  (one-sided with ``direction``), b_i = 0, or with ``tau`` > 0 a baseline following θ̂_i
  with that time constant, frozen while in alarm. For f_s in continuous operation: σ(f_s)
  grows from 3 mrad to 10 mrad over 100 s (ACTUATOR.md), so a C·σ bound rises to the small
  fault's size, and f̂_s itself wanders by up to ≈ 10 mrad without a fault (measured on
  shift runs), slowly; a sensor offset is a change within 0.2 s, and its removal returns
  θ̂ to the baseline, so the alarm clears and the sensor returns to OK.
- ``offset`` (the position sensor in continuous operation, on a filter without f_s decay):
  ``level`` against the baseline (``tau``, frozen while in alarm), but in alarm the alarm
  clears once the statistic is below ``max(C, clear_fraction·peak)``, peak being the largest
  value since the alarm started, and b is then re-set to θ̂ (re-anchoring). Why: σ(f_s)
  grows like √t there (the common shift of s0, s_l against f_s is not observable), so f̂_s is
  decided on its changes; a removal brings θ̂ back nearer to b than to the level the offset
  reached even when θ̂ wandered by more than C during the hold, so the alarm cannot latch,
  and what the removal leaves behind in the f_s / position split is not a new fault.
- ``steps`` (continuous operation, on a filter with a weak f_a decay): decisions on the steps
  of θ̂, booked against the open load and fault by several hypotheses
  (:mod:`fdi_ros.detection.steps`); the statistic is the booked open fault in θ's unit, the
  alarm is ``direction·F > C``; settings ``event``, ``size_sigma``, ``size_rel``,
  ``sigma_split``, ``sigma_sat``, ``cost_fault``, ``cost_load``, ``cost_overlap``, ``cost_open``,
  ``load_sign``, ``sat_demand``, ``tau`` (the reference level's time constant).
- ``ambiguous_load`` (``threshold``, ``load_baseline``; the factor N·Kq in N·m
  per unit of θ, 0 = off): for a plant where a load step and a current step are the same
  signal (the rigid set 1): an alarm is reported as "actuator current or load: ambiguous"
  at WARN, with both candidates (f_a in A, Q_l = −factor·f_a in N·m) in the status values.
  The alarm itself (``active``) is unchanged.
- ``direction`` (all rules): +1 or −1 makes the test one-sided, ``direction·θ̂/σ > C``.
  The actuator current uses +1: the usual load torque (Q_l > 0) is equivalent to a
  *negative* current bias, so the sign separates a positive current fault from the load's
  onset in steady state; a negative current fault beside the usual load is the hard
  "same-sign" case and is reported separately.
- every rule can add persistence: ``on_count`` consecutive exceedances to raise the alarm
  and ``off_count`` consecutive non-exceedances to clear it;
- ``nis_gate`` (optional, threshold/cusum): no alarm can *start* while one of the last
  ``hold`` samples had a NIS above the gate (the model could not explain the innovation,
  as at a reference step into saturation or an unmodelled load step); an alarm already
  raised is kept. A real fault that the model explains starts the alarm once its
  transient has passed.
- ``step_gate_param`` + ``step_gate`` + ``step_hold`` (optional, every rule): the
  command gate. No alarm can start for ``step_hold`` samples after the named estimate
  jumped by more than ``step_gate`` in one sample. The actuator watches n_f, the filtered
  speed command: a reference step moves it by Kp·ΔA = 40–380 rad/s, while a current or
  sensor fault or a load step moves it by a few rad/s through the position loop. It is a
  known-input transient (often into the current limit) that the soft model reproduces
  poorly. A missing or non-finite estimate of the watched name leaves the gate inactive.

Isolation: the faults are decided independently; a status says which fault it is. Levels
follow diagnostic_msgs: OK 0, WARN 1 (statistic above ``warn_fraction`` of the threshold),
ERROR 2 (fault detected). ROS-free; the detector node wraps it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..params import FAULT_RULE, ParamError
from ..params import by_name as schema_by_name
from ..params import check
from ..params import names as schema_names
from .steps import SETTINGS as STEPS_SETTINGS
from .steps import StepLedger, demand_at_limit

OK, WARN, ERROR, STALE = 0, 1, 2, 3

FAULTS = {
    "actuator_current": ("f_a", "actuator current", "A"),
    "position_sensor": ("f_s", "position sensor", "rad"),
}


RULES = schema_by_name(FAULT_RULE)["rule"].choices      # the schema's list of rules
#: the rules decided against a threshold C (the CUSUM's is h)
RULES_WITH_C = tuple(r for r in RULES if r != "cusum")


class DetectorConfigError(ValueError):
    pass


@dataclass
class FaultRule:
    fault: str                 # key, e.g. actuator_current
    param: str                 # estimated parameter, e.g. f_a
    label: str                 # human name, e.g. "actuator current"
    unit: str = ""
    rule: str = "threshold"    # threshold | cusum | rebase | load_baseline | level | offset
    C: float = 5.0             # threshold multiplier (threshold rule)
    k: float = 0.5             # CUSUM drift (in σ)
    h: float = 10.0            # CUSUM decision level
    on_count: int = 1
    off_count: int = 1
    warn_fraction: float = 0.8
    nis_gate: float = 0.0      # 0 = off
    hold: int = 3              # rebase: samples re-based after a NIS spike
    tau: float = 0.0           # rebase: baseline time constant [s] (0 = frozen)
    warmup: float = 0.1        # no alarm within this many seconds of the first estimate
    direction: int = 0         # 0 two-sided, +1/−1 one-sided (every rule)
    step_gate_param: str = ""  # command gate: an estimate whose one-sample jump blocks starts
    step_gate: float = 0.0     # command gate: |Δ| per sample above which starts are blocked (0 = off)
    step_hold: int = 0         # command gate: samples an alarm start stays blocked after a jump
    load_margin: float = 1.0   # load_baseline: drop below the baseline that means a load [param units]
    load_clear: float = 0.5    # load_baseline: fraction of load_margin the estimate must rise back to
    ambiguous_load: float = 0.0  # N·m per unit of θ: alarms reported as "current or load: ambiguous"
    clear_fraction: float = 0.5  # offset: in alarm, clear below this fraction of the level reached
    event: float = 1.0         # steps: a step of θ̂ larger than this opens an event [param units]
    size_sigma: float = 0.4    # steps: spread of a known size (absolute part) [param units]
    size_rel: float = 0.1      # steps: spread of a known size (relative part)
    sigma_split: float = 0.7   # steps: spread of a re-split of the level [param units]
    sigma_sat: float = 0.0     # steps: the same across the embedded current limit (0 = as sigma_split)
    cost_fault: float = 6.0    # steps: cost of a new fault (χ² units)
    cost_load: float = 2.0     # steps: cost of a new load
    cost_overlap: float = 4.0  # steps: extra cost of two changes at once
    cost_open: float = 0.0     # steps: cost per second of each open load or fault (at most cost_fault)
    load_sign: int = -1        # steps: sign of a load's step of θ̂ (−1: Q_l > 0 lowers f_a; 0 either)
    sat_demand: tuple = ()     # steps: [Kr, taui, limit] of the embedded drive demand (empty = off)

    @classmethod
    def from_dict(cls, fault: str, d: dict) -> "FaultRule":
        default = FAULTS.get(fault, (None, fault.replace("_", " "), ""))
        d = dict(d)
        unknown = sorted(set(d) - schema_names(FAULT_RULE))
        if unknown:
            raise DetectorConfigError(f"{fault}: unknown setting(s) {unknown}")
        param = d.get("param", default[0])
        if not isinstance(param, str) or not param:
            raise DetectorConfigError(f"{fault}.param: the estimated parameter name is missing")
        rule = d.get("rule", "threshold")
        if rule not in RULES:
            raise DetectorConfigError(f"{fault}.rule: must be one of {', '.join(RULES)}, got {rule!r}")
        schema = schema_by_name(FAULT_RULE)
        if rule in RULES_WITH_C and "C" not in d:
            raise DetectorConfigError(f"{fault}.C: threshold multiplier missing (run 'fdi calibrate')")

        def num(name, _lo=None, default_v=None, _integer=False):
            """The setting checked by its schema entry (fdi_ros.params.FAULT_RULE)."""
            p = schema[name]
            try:
                return check(p, d.get(name, p.default if default_v is None else default_v),
                             f"{fault}.{name}")
            except ParamError as e:
                raise DetectorConfigError(str(e)) from None

        if rule == "load_baseline" and d.get("direction", 0) not in (-1, 1):
            raise DetectorConfigError(f"{fault}.direction: the load_baseline rule needs the fault's "
                                      f"sign, +1 or -1 (a load is the opposite sign), got "
                                      f"{d.get('direction', 0)!r}")
        num("load_clear")
        gate_param = d.get("step_gate_param", "")
        if not isinstance(gate_param, str):
            raise DetectorConfigError(f"{fault}.step_gate_param: must be the name of an estimate "
                                      f"(e.g. n_f, the filtered speed command), got {gate_param!r}")
        if num("step_gate", 0.0, 0.0) > 0 and not gate_param:
            raise DetectorConfigError(f"{fault}.step_gate: set step_gate_param, the estimate whose "
                                      f"jumps the gate watches")

        return cls(fault=fault, param=param, label=str(d.get("label", default[1])),
                   unit=str(d.get("unit", default[2])), rule=rule,
                   C=num("C", 0.0, 5.0), k=num("k", 0.0, 0.5), h=num("h", 0.0, 10.0),
                   on_count=num("on_count", 1, 1, True), off_count=num("off_count", 1, 1, True),
                   warn_fraction=num("warn_fraction", 0.0, 0.8), nis_gate=num("nis_gate", 0.0, 0.0),
                   hold=num("hold", 1, 3, True), tau=num("tau", 0.0, 0.0),
                   warmup=num("warmup", 0.0, 0.1), direction=num("direction"),
                   step_gate_param=gate_param, step_gate=num("step_gate", 0.0, 0.0),
                   step_hold=num("step_hold", 0, 0, True),
                   load_margin=num("load_margin", 0.0, 1.0), load_clear=num("load_clear", 0.0, 0.5),
                   ambiguous_load=num("ambiguous_load", 0.0, 0.0),
                   clear_fraction=num("clear_fraction"),
                   **{k: num(k) for k in STEPS_SETTINGS if k != "sat_demand"},
                   sat_demand=_sat_demand(fault, num("sat_demand")))


def _sat_demand(fault: str, v) -> tuple:
    v = tuple(float(x) for x in v)
    if v and (len(v) != 3 or not all(math.isfinite(x) and x > 0 for x in v)):
        raise DetectorConfigError(f"{fault}.sat_demand: expected [] or three positive numbers "
                                  f"[Kr, taui, limit] (the drive's PI gain, integral time and "
                                  f"current limit), got {list(v)!r}")
    return v


def setting_number(fault: str, d: dict, name: str, lo, default, integer: bool = False):
    """``d[name]`` (or ``default``) validated as a finite number (an integer) >= ``lo``;
    the error names ``<fault>.<name>``."""
    v = d.get(name, default)
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v) or v < lo:
        kind = "an integer" if integer else "a number"
        raise DetectorConfigError(f"{fault}.{name}: must be {kind} >= {lo}, got {v!r}")
    return int(v) if integer else float(v)


def _direction(fault: str, v) -> int:
    if isinstance(v, bool) or v not in (-1, 0, 1):
        raise DetectorConfigError(f"{fault}.direction: must be -1, 0 or 1, got {v!r}")
    return int(v)


@dataclass
class FaultStatus:
    fault: str
    label: str
    param: str
    level: int
    active: bool
    estimate: float
    sigma: float
    statistic: float           # |θ̂|/σ (threshold), the CUSUM statistic, or θ̂ − b (load_baseline)
    threshold: float           # C (threshold, load_baseline) or h (cusum), in the statistic's units
    onset: float | None        # time the current alarm started
    message: str
    t: float
    gated: bool = False        # an alarm could not start at this sample (NIS gate)
    bound: float = math.nan    # the alarm bound on the estimate itself, in its unit (plots, dashboards)
    values: dict = field(default_factory=dict)  # extra status values (ambiguity candidates), name -> value


@dataclass
class _State:
    active: bool = False
    on_run: int = 0
    off_run: int = 0
    onset: float | None = None
    g_pos: float = 0.0
    g_neg: float = 0.0
    base: float = 0.0
    hold_left: int = 0
    t_last: float | None = None
    t_first: float | None = None
    gate_left: int = 0
    gate_prev: float | None = None
    load: bool = False
    peak: float = 0.0          # offset: the largest statistic since the alarm started
    ledger: object = None      # steps: the StepLedger


class Detector:
    """Applies one :class:`FaultRule` per fault to a stream of estimates."""

    def __init__(self, rules: list[FaultRule]):
        if not rules:
            raise DetectorConfigError("no faults configured")
        self.rules = list(rules)
        self.reset()

    @classmethod
    def from_dict(cls, d: dict) -> "Detector":
        return cls(rules_from_params(d))

    def reset(self) -> None:
        self._st = {r.fault: _State() for r in self.rules}

    def step(self, t: float, estimates: dict, nis: float | None = None) -> list[FaultStatus]:
        """``estimates``: name → (mean, σ). Returns one status per configured fault."""
        out = []
        for r in self.rules:
            st = self._st[r.fault]
            mean, sigma = estimates.get(r.param, (math.nan, math.nan))
            if not (math.isfinite(mean) and math.isfinite(sigma) and sigma > 0):
                out.append(FaultStatus(r.fault, r.label, r.param, ERROR, st.active, mean, sigma,
                                       math.nan, math.nan, st.onset,
                                       f"no valid estimate of {r.param}", t))
                continue
            spike = r.nis_gate > 0 and nis is not None and nis > r.nis_gate
            stat, thr = STATISTICS[r.rule](st, r, t, mean, sigma, spike, estimates)
            if st.t_first is None:
                st.t_first = t
            exceed = stat > thr and (t - st.t_first) >= r.warmup
            if spike and r.rule != "rebase":
                st.gate_left = r.hold
            if r.step_gate > 0:
                # command gate: a jump of the watched estimate (the filtered speed command n_f
                # at a reference step) starts a transient the fault model does not describe
                g = estimates.get(r.step_gate_param, (math.nan, math.nan))[0]
                if math.isfinite(g):
                    if st.gate_prev is not None and abs(g - st.gate_prev) > r.step_gate:
                        st.gate_left = max(st.gate_left, r.step_hold)
                    st.gate_prev = g
            gated = st.gate_left > 0
            st.gate_left = max(0, st.gate_left - 1)
            ended = persist(st, exceed, gated and not st.active, r.on_count, r.off_count, t)
            if ended and r.rule == "cusum":
                st.g_pos = st.g_neg = 0.0
            if r.rule == "offset":
                offset_after(st, mean, ended)
            values = {}
            if r.rule == "steps":
                values = {"booked_load": st.ledger.load, "booked_fault": st.ledger.fault,
                          "evidence": st.ledger.evidence}
            if st.active and r.ambiguous_load > 0:
                # a load step and a current step are the same signal here: say so
                level = WARN
                f = stat if r.rule == "load_baseline" else mean
                values = {"candidate_f_a": f, "candidate_Q_l": -r.ambiguous_load * f}
                msg = (f"{r.label} or load: ambiguous since t={st.onset:.3f} s: "
                       f"{r.param} {f:+.3g} {r.unit} or a load change of "
                       f"{-r.ambiguous_load * f:+.3g} N·m (the plant shows no difference)")
            elif st.active:
                level = ERROR
                msg = (f"{r.label} fault detected since t={st.onset:.3f} s: "
                       f"{r.param}={mean:+.4g} {r.unit} ({stat:.1f} > {thr:.1f})")
            elif stat > thr:
                level = WARN
                why = ("held by a gate (reference step or innovation spike)" if gated
                       else f"confirming ({r.on_count} consecutive samples raise the alarm)")
                msg = f"{r.label} above fault threshold ({stat:.2g} > {thr:.2g}), {why}"
            elif stat > r.warn_fraction * thr:
                level = WARN
                msg = f"{r.label} approaching fault threshold ({stat:.2g} of {thr:.2g})"
            else:
                level = OK
                msg = f"{r.label} OK"
            out.append(FaultStatus(r.fault, r.label, r.param, level, st.active, mean, sigma,
                                   stat, thr, st.onset, msg, t, gated, _bound(r, st, sigma), values))
        return out


def _signed(r: FaultRule, v: float) -> float:
    """|v| for a two-sided rule, direction·v for a one-sided one."""
    return abs(v) if r.direction == 0 else r.direction * v


def _threshold(st, r, t, mean, sigma, spike, estimates):
    """|θ̂|/σ (one-sided: direction·θ̂/σ) against C: the seed's rule."""
    return _signed(r, mean / sigma), r.C


def _cusum(st, r, t, mean, sigma, spike, estimates):
    """Two one-sided CUSUMs of z = θ̂/σ with slack k, against h."""
    z = mean / sigma
    st.g_pos = max(0.0, st.g_pos + z - r.k) if r.direction >= 0 else 0.0
    st.g_neg = max(0.0, st.g_neg - z - r.k) if r.direction <= 0 else 0.0
    return max(st.g_pos, st.g_neg), r.h


def _rebase(st, r, t, mean, sigma, spike, estimates):
    """(θ̂ − b)/σ against C, the baseline b re-set to θ̂ for ``hold`` samples after an
    innovation spike and following θ̂ slowly (``tau``) otherwise, frozen while in alarm."""
    if spike:
        st.hold_left = r.hold
    if not st.active:
        if st.hold_left > 0:
            st.base = mean
        elif r.tau > 0 and st.t_last is not None:
            a = min(1.0, max(0.0, t - st.t_last) / r.tau)
            st.base += a * (mean - st.base)
    st.hold_left = max(0, st.hold_left - 1)
    st.t_last = t
    return _signed(r, (mean - st.base) / sigma), r.C


def _load_baseline(st, r, t, mean, sigma, spike, estimates):
    return load_baseline_step(st, r, t, mean), r.C


def _level(st, r, t, mean, sigma, spike, estimates):
    """θ̂ − b against C (θ's unit), b a slow baseline (``tau``) frozen while in alarm."""
    if r.tau > 0:
        if st.t_last is None:
            st.base = mean
        elif not st.active:
            st.base += min(1.0, max(0.0, t - st.t_last) / r.tau) * (mean - st.base)
        st.t_last = t
    return _signed(r, mean - st.base), r.C


def _offset(st, r, t, mean, sigma, spike, estimates):
    return offset_step(st, r, t, mean)


def _steps(st, r, t, mean, sigma, spike, estimates):
    """The booked open fault of the step ledger (:mod:`.steps`) against C."""
    if st.ledger is None:
        st.ledger = StepLedger()
    return _signed(r, st.ledger.update(r, t, mean, demand_at_limit(r, estimates))), r.C


#: rule name → its statistic and threshold for one sample:
#: f(state, rule, t, θ̂, σ, innovation spike, all estimates) → (statistic, threshold)
STATISTICS = {"threshold": _threshold, "cusum": _cusum, "rebase": _rebase,
              "load_baseline": _load_baseline, "level": _level, "offset": _offset,
              "steps": _steps}


def _bound(r: FaultRule, st: _State, sigma: float) -> float:
    """Where the alarm starts, on the estimate's own scale (one-sided rules: the side that
    alarms; two-sided: the upper one): C·σ (threshold), b ± C·σ (rebase), b ± C
    (load_baseline), NaN for the CUSUM (its statistic is not a level)."""
    sign = r.direction or 1
    if r.rule == "threshold":
        return sign * r.C * sigma
    if r.rule == "rebase":
        return st.base + sign * r.C * sigma
    if r.rule == "load_baseline":
        return st.base + sign * r.C
    if r.rule in ("level", "offset"):
        return st.base + sign * r.C
    return math.nan


def load_baseline_step(st: _State, r: FaultRule, t: float, mean: float) -> float:
    """One sample of the ``load_baseline`` statistic ``direction·(θ̂ − b)`` (0 while a load
    is believed present); updates the baseline ``st.base`` and the load flag ``st.load``."""
    sign = r.direction or 1
    x = sign * (mean - st.base)
    if x < -r.load_margin:
        st.load = True
    elif st.load and x > -r.load_clear * r.load_margin:
        st.load = False
    if not st.load and not st.active and st.t_last is not None and r.tau > 0:
        a = min(1.0, max(0.0, t - st.t_last) / r.tau)
        st.base += a * (mean - st.base)
    st.t_last = t
    return 0.0 if st.load else x


def offset_step(st: _State, r: FaultRule, t: float, mean: float) -> tuple[float, float]:
    """One sample of the ``offset`` rule: the statistic ``|θ̂ − b|`` (one-sided:
    ``direction·(θ̂ − b)``) against the baseline b (time constant ``tau``, frozen while in
    alarm), and the bound it is compared with: C, or in alarm the clear bound
    ``max(C, clear_fraction·peak)``, peak being the largest statistic since the alarm
    started. Updates ``st.base`` and ``st.peak``."""
    if st.t_last is None:
        st.base = mean
    elif not st.active and r.tau > 0:
        st.base += min(1.0, max(0.0, t - st.t_last) / r.tau) * (mean - st.base)
    st.t_last = t
    dv = mean - st.base
    stat = abs(dv) if r.direction == 0 else r.direction * dv
    if not st.active:
        st.peak = 0.0
        return stat, r.C
    st.peak = max(st.peak, stat)
    return stat, max(r.C, r.clear_fraction * st.peak)


def offset_after(st: _State, mean: float, ended: bool) -> None:
    """After the ``offset`` rule's persistence step: when its alarm has just cleared, the
    baseline is re-set to the current estimate (re-anchoring). Where θ̂ came back to, not the
    pre-fault baseline, is the reference for the next change: what the fault left behind in
    the split between f_s and the position states (or their slow wander during the fault) is
    not a new fault."""
    if ended:
        st.base = mean
        st.peak = 0.0


def persist(st, exceed: bool, blocked: bool, on_count: int, off_count: int, t: float) -> bool:
    """Persistence: ``on_count`` consecutive exceedances (not ``blocked``) raise the alarm of
    state ``st`` (``active``, ``onset``, ``on_run``, ``off_run``), ``off_count`` consecutive
    non-exceedances clear it. Returns True when an alarm has just been cleared."""
    if exceed and not blocked:
        st.on_run += 1
        st.off_run = 0
    elif not exceed:
        st.off_run += 1
        st.on_run = 0
    else:
        st.on_run = 0
    if not st.active and st.on_run >= on_count:
        st.active, st.onset = True, t
    elif st.active and st.off_run >= off_count:
        st.active, st.onset = False, None
        return True
    return False


def rules_from_params(d: dict) -> list[FaultRule]:
    """Build rules from (flattened or nested) detector parameters: ``faults: [names]`` and
    per fault ``<name>.C``, ``<name>.rule``, …"""
    from ..estimation.config import _unflatten

    d = _unflatten(dict(d))
    faults = d.get("faults", list(FAULTS))
    if isinstance(faults, str) or not isinstance(faults, (list, tuple)) or not faults:
        raise DetectorConfigError(f"faults: expected a non-empty list of fault names, got {faults!r}")
    rules = []
    for f in faults:
        sec = d.get(f)
        if not isinstance(sec, dict):
            raise DetectorConfigError(f"{f}: settings missing (expected '{f}.C' etc.; run 'fdi calibrate')")
        rules.append(FaultRule.from_dict(f, sec))
    return rules
