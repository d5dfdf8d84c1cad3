"""One declarative parameter schema for the estimator, the detector and the replay (ROS-free).

Each parameter is one :class:`Param`: name, type, default, range or choices, unit,
description and whether it may change while a node runs (``live``) or only at start-up
(read-only). The same records drive three things, so they cannot drift apart:

- the core validation (:func:`check`: type, range, choices; the error names the parameter
  and says why, e.g. ``plant.alpha: must be a number > 0, got 0.0``), used by
  ``EKFConfig.from_dict``, ``FaultRule.from_dict`` and the node-level checks, and the sets
  of known keys (:func:`names`);
- the ROS ``ParameterDescriptor`` of every declared parameter (``nodes/_common.py``:
  description with unit and default, ``read_only`` for start-up-only ones, an integer or
  floating-point range where one applies);
- the parameter tables of docs/NODES.md (:func:`markdown_table`; ``python -m
  fdi_ros.params --write docs/NODES.md`` regenerates them, ``--check`` fails when they differ;
  test/test_params_schema.py runs the check).

Names of a fault's rule settings are relative (``C``; on the node ``<fault>.C``); the
physical plant parameters are ``plant.<name>``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: "any" accepts every value (validated elsewhere, e.g. a matrix)
TYPES = ("bool", "int", "float", "str", "str_list", "int_list", "float_list", "any")

#: a required parameter (no default; the preset or the user must give it)
REQUIRED = object()


class ParamError(ValueError):
    """A parameter value is of the wrong type or out of its range; the message names it."""


@dataclass(frozen=True)
class Param:
    name: str
    type: str
    default: object
    description: str
    unit: str = ""
    min: float | None = None       # lower bound (inclusive unless min_open)
    max: float | None = None       # upper bound (inclusive unless max_open)
    min_open: bool = False
    max_open: bool = False
    finite: bool = True            # float: nan/inf refused (nan always is)
    choices: tuple = ()
    live: bool = False             # may change while the node runs (else read-only)
    expect: str = ""               # custom "must be …" text (keeps a message users know)
    default_text: str = ""         # how the default is shown in the docs, if not repr-able

    # ------------------------------------------------------------------ text
    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        parts = []
        if self.min is not None:
            parts.append(f"{'>' if self.min_open else '>='} {_num(self.min)}")
        if self.max is not None:
            parts.append(f"{'<' if self.max_open else '<='} {_num(self.max)}")
        return " and ".join(parts)

    def must(self) -> str:
        """What a valid value is, in words (the error's ``must be …``)."""
        if self.expect:
            return self.expect
        kind = {"bool": "true or false", "int": "an integer", "float": "a number",
                "str": "a string", "str_list": "a list of strings", "int_list": "a list of integers",
                "float_list": "a list of numbers", "any": "a value"}[self.type]
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        r = self.range_text()
        return f"{kind} {r}" if r else kind

    def default_shown(self) -> str:
        if self.default_text:
            return self.default_text
        if self.default is REQUIRED:
            return "required"
        v = self.default
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f"`{v}`" if v else '""'
        if isinstance(v, (list, tuple)):
            return "`[" + ", ".join(str(x) for x in v) + "]`"
        return _num(v)


def _num(x) -> str:
    """A bound or default in words: 0 and 1 for 0.0 and 1.0, 1.2e+04 style otherwise."""
    if isinstance(x, float):
        return str(int(x)) if x.is_integer() and abs(x) < 1e6 else f"{x:g}"
    return repr(x)


def check(p: Param, v, name: str | None = None):
    """``v`` validated against ``p`` (ints accepted for floats and converted); ParamError
    naming ``name`` (default ``p.name``) and why otherwise."""
    name = name or p.name

    def bad():
        return ParamError(f"{name}: must be {p.must()}, got {v!r}")

    t = p.type
    if t == "any":
        return v
    if t == "bool":
        if not isinstance(v, bool):
            raise bad()
        return v
    if t == "str":
        if not isinstance(v, str):
            raise bad()
        if p.choices and v not in p.choices:
            raise bad()
        return v
    if t in ("str_list", "int_list", "float_list"):
        if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)):
            raise bad()
        et = {"str_list": "str", "int_list": "int", "float_list": "float"}[t]
        item = Param(p.name, et, None, "", min=p.min, max=p.max, min_open=p.min_open,
                     max_open=p.max_open, finite=p.finite)
        out = []
        for x in v:
            try:
                out.append(check(item, x, name))
            except ParamError:
                raise bad() from None
        return out
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise bad()
    if t == "int" and not isinstance(v, int):
        raise bad()
    if t == "float":
        if math.isnan(v) or (p.finite and not math.isfinite(v)):
            raise bad()
    if p.choices and v not in p.choices:
        raise bad()
    if p.min is not None and (v <= p.min if p.min_open else v < p.min):
        raise bad()
    if p.max is not None and (v >= p.max if p.max_open else v > p.max):
        raise bad()
    return int(v) if t == "int" else float(v)


def get(schema, name: str, d: dict, label: str | None = None, default=None):
    """``d[name]`` (or the schema's default) validated; ``label`` names it in errors."""
    p = by_name(schema)[name]
    if name in d:
        v = d[name]
    else:
        v = p.default if default is None else default
        if v is REQUIRED:
            raise ParamError(f"{label or name}: missing (required)")
    return check(p, v, label or name)


def by_name(schema) -> dict:
    key = id(schema)
    m = _BY_NAME.get(key)
    if m is None:
        m = _BY_NAME[key] = {p.name: p for p in schema}
    return m


_BY_NAME: dict = {}


def names(schema) -> set:
    return {p.name for p in schema}


def S(name, type_, default, description, **kw) -> Param:  # noqa: N802 (short table rows)
    return Param(name, type_, default, description, **kw)


# ============================================================================== estimator core
ESTIMATOR = (
    S("preset", "str", "ekf_nl", "shipped parameter file whose values are the defaults for keys "
      "not given (`ekf_nl`, `ekf_l`, `ekf_nl_seed`, `ekf_l_seed`, `rotor`, …)"),
    S("model", "str", REQUIRED, "model of the plant the filter runs on (`linear`, `soft`, `rotor`)",
      default_text="from the preset"),
    S("estimate", "str_list", ["f_a", "f_s"], "θ: the model parameters estimated as random walks "
      "(a subset of the model's exogenous parameters)"),
    S("Q1", "any", REQUIRED, "state noise intensity (n_x × n_x; scalar, diagonal or row-major full)",
      default_text="from the preset"),
    S("Q2", "any", REQUIRED, "parameter pseudonoise covariance per sample (n_θ × n_θ)",
      default_text="from the preset"),
    S("R", "any", REQUIRED, "measurement covariance of y (positive definite)", default_text="from the preset"),
    S("P0", "any", REQUIRED, "initial covariance of z = [x; θ] (positive definite)",
      default_text="from the preset"),
    S("x0", "any", 0.0, "initial state (scalar or n_x values)"),
    S("theta0", "any", 0.0, "initial θ (scalar or n_θ values)"),
    S("theta_decay", "any", 0.0, "per-sample decay fraction of each θ, in [0, 1) (Fθ = ln(1 − d)/T)"),
    S("sample_time", "float", REQUIRED, "nominal sample time Δt; sub-steps scale with the actual "
      "interval", unit="s", min=0.0, min_open=True, expect="a positive number",
      default_text="the model's T"),
    S("integrator", "str", "rk4", "integration of the model between samples", choices=("rk4", "euler")),
    S("substeps", "int", 20, "integration sub-steps per nominal sample", min=1),
    S("input_noise_std", "float", 0.0, "held speed-demand noise σ mapped through the ZOH input map "
      "(0 = off)", unit="rad/s", min=0.0),
    S("q_discretization", "str", "euler", "`euler`: Qd = Q·Δt (seed eq. 6); `van_loan`: exact for "
      "the linearised model", choices=("euler", "van_loan")),
    S("plant", "any", None, "physical parameters of the model (`plant.<name>`, below)",
      default_text="the model's"),
    S("guard_nis", "float", 0.0, "NIS divergence guard: mean NIS over `guard_window` samples above "
      "this re-initialises the filter (0 = off)", min=0.0, finite=False),
    S("guard_window", "int", 50, "samples of the NIS divergence guard's mean", min=1),
    S("theta_min", "any", None, "lower bounds on θ (null = unbounded)", default_text="unbounded"),
    S("theta_max", "any", None, "upper bounds on θ (null = unbounded)", default_text="unbounded"),
    S("backend", "str", "numpy", "`numpy` (plain path), `numba` (compiled) or `auto`",
      choices=("numpy", "numba", "auto")),
    S("max_gap", "float", 1.0, "longest interval the filter predicts across; a later sample is "
      "held (0 = no limit)", unit="s", min=0.0, expect="a number of seconds >= 0 (0 = no limit)"),
    S("load_compensation", "float", 0.0, "load compensation rate α (soft model with f_a estimated: "
      "the load carried in f_a moves the current limit; 0 = off)", min=0.0, max=1.0,
      expect="a rate in [0, 1] (0 = off)"),
)

# the actuator's physical parameters (models/actuator.ActuatorParams; `plant.<name>`)
_POS = dict(min=0.0, min_open=True)
_NONNEG = dict(min=0.0)
PLANT_ACTUATOR = (
    S("T", "float", 0.01, "sample time of the plant", unit="s", **_POS),
    S("alpha", "float", 0.978, "position sensor scale factor α (y₂ = s_m/α)", **_POS),
    S("N", "float", 50.0, "gear ratio motor : output", **_POS),
    S("Kq", "float", 0.30, "torque constant", unit="N·m/A", **_POS),
    S("Jm", "float", 2.0e-4, "motor + gear input inertia", unit="kg·m²", **_POS),
    S("Jl", "float", 0.10, "load inertia at the output", unit="kg·m²", **_POS),
    S("bm", "float", 1.0e-4, "motor viscous friction", unit="N·m·s/rad", **_NONNEG),
    S("Kr", "float", 0.10, "velocity PI gain", unit="A/(rad/s)", **_POS),
    S("taui", "float", 0.030, "velocity PI integral time", unit="s", **_POS),
    S("Kp", "float", 800.0, "position PI gain", unit="(rad/s)/rad", **_POS),
    S("Tip", "float", 0.5, "position PI integral time", unit="s", **_POS),
    S("imax", "float", 10.0, "current limit", unit="A", **_POS),
    S("nmax", "float", 300.0, "speed command limit", unit="rad/s", **_POS),
    S("tauf", "float", 0.005, "speed reference filter time constant", unit="s", **_POS),
    S("kg", "float", 1.2e4, "gear stiffness, output side", unit="N·m/rad", **_NONNEG),
    S("dg", "float", 6.0, "gear damping, output side", unit="N·m·s/rad", **_NONNEG),
    S("beta", "float", 1.0e-3, "backlash half width (complex model)", unit="rad", **_NONNEG),
    S("Qcm", "float", 0.03, "motor Coulomb friction", unit="N·m", **_NONNEG),
    S("Qsm", "float", 0.05, "motor stiction (complex model)", unit="N·m", **_NONNEG),
    S("Qcl", "float", 2.0, "load Coulomb friction", unit="N·m", **_NONNEG),
    S("Qsl", "float", 3.0, "load stiction (complex model)", unit="N·m", **_NONNEG),
    S("smax", "float", 0.5, "load end stops (complex model)", unit="rad", **_POS),
    S("vsmooth", "float", 0.5, "tanh friction smoothing width, motor-side speed", unit="rad/s", **_POS),
    S("antiwindup", "float", 1.0, "soft model: 1 = smooth anti-windup of i2, 0 = none", min=0.0, max=1.0),
    S("aw_di", "float", 0.5, "soft anti-windup: width of the current gate around imax", unit="A", **_POS),
    S("aw_de", "float", 1.0, "soft anti-windup: width of the speed-error gate", unit="rad/s", **_POS),
    S("limit_width", "float", 0.0, "soft current limit: 0 = imax·tanh(i/imax); > 0 = clip with "
      "rounded corners of this half width", unit="A", **_NONNEG),
)

# ============================================================================== detector rules
FAULT_RULE = (
    S("param", "str", "", "the estimated parameter θ_i watched (`f_a`, `f_s`, …)",
      default_text="by fault (`f_a`, `f_s`)"),
    S("label", "str", "", "human name in the status name and messages", default_text="by fault"),
    S("unit", "str", "", "unit of the parameter (messages)", default_text="by fault"),
    S("rule", "str", "threshold", "decision rule",
      choices=("threshold", "cusum", "rebase", "load_baseline", "level", "offset", "steps"), live=True),
    S("C", "float", REQUIRED, "threshold multiplier: alarm while the statistic > C (C·σ on θ̂; "
      "load_baseline: in the parameter's unit)", min=0.0, live=True,
      default_text="required (threshold, rebase, load_baseline)"),
    S("k", "float", 0.5, "CUSUM drift", unit="σ", min=0.0, live=True),
    S("h", "float", 10.0, "CUSUM decision level", min=0.0, live=True),
    S("on_count", "int", 1, "consecutive exceedances that raise the alarm", min=1, live=True),
    S("off_count", "int", 1, "consecutive non-exceedances that clear it", min=1, live=True),
    S("warn_fraction", "float", 0.8, "WARN while the statistic is above this fraction of the threshold",
      min=0.0, live=True),
    S("nis_gate", "float", 0.0, "no alarm can start while one of the last `hold` samples had a NIS "
      "above this (0 = off)", min=0.0, live=True),
    S("hold", "int", 3, "samples of the NIS gate (rebase: samples re-based after a NIS spike)", min=1,
      live=True),
    S("tau", "float", 0.0, "baseline time constant (rebase, load_baseline, level, offset; 0 = frozen)", unit="s",
      min=0.0, live=True),
    S("warmup", "float", 0.1, "no alarm within this time of the first estimate", unit="s", min=0.0,
      live=True),
    S("direction", "int", 0, "0 two-sided, +1/−1 one-sided (load_baseline: the fault's sign)",
      choices=(-1, 0, 1), live=True),
    S("step_gate_param", "str", "", "command gate: the estimate whose one-sample jumps block alarm "
      "starts (e.g. `n_f`)", live=True),
    S("step_gate", "float", 0.0, "command gate: jump per sample above which starts are blocked "
      "(0 = off)", min=0.0, live=True),
    S("step_hold", "int", 0, "command gate: samples an alarm start stays blocked after a jump", min=0,
      live=True),
    S("load_margin", "float", 1.0, "load_baseline: drop below the baseline that means a load "
      "(parameter's unit)", min=0.0, live=True),
    S("load_clear", "float", 0.5, "load_baseline: fraction of load_margin the estimate must rise "
      "back to", min=0.0, max=1.0, live=True,
      expect="a fraction of load_margin in [0, 1] (the load is over once the estimate is back within it)"),
    S("ambiguous_load", "float", 0.0, "threshold, load_baseline: N·m per unit of θ; an alarm is "
      "reported as \"current or load: ambiguous\" with both candidates (0 = off)", unit="N·m",
      min=0.0, live=True),
    S("clear_fraction", "float", 0.5, "offset: in alarm, the statistic must fall below this "
      "fraction of the largest value it reached (and below C) to clear; the baseline is then "
      "re-set to the estimate", min=0.0, max=1.0, live=True,
      expect="a fraction in [0, 1] of the level the alarm reached"),
    S("event", "float", 1.0, "steps: a step of the estimate larger than this opens an event "
      "(parameter's unit)", min=0.0, live=True),
    S("size_sigma", "float", 0.4, "steps: spread of a known size, absolute part (parameter's unit)",
      min=0.0, live=True),
    S("size_rel", "float", 0.1, "steps: spread of a known size, relative part", min=0.0, live=True),
    S("sigma_split", "float", 0.7, "steps: spread of a re-split of the level (parameter's unit)",
      min=0.0, live=True),
    S("sigma_sat", "float", 0.0, "steps: the same for a step across the embedded current limit "
      "(0 = sigma_split)", min=0.0, live=True),
    S("cost_fault", "float", 6.0, "steps: cost of a new fault (χ² units)", min=0.0, live=True),
    S("cost_load", "float", 2.0, "steps: cost of a new load (χ² units)", min=0.0, live=True),
    S("cost_overlap", "float", 4.0, "steps: extra cost of two changes at once", min=0.0, live=True),
    S("cost_open", "float", 0.0, "steps: cost per second of each open load or fault, up to "
      "cost_fault in all (χ² units)", min=0.0, live=True),
    S("load_sign", "int", -1, "steps: sign of a load's step of the estimate (−1: Q_l > 0 lowers "
      "f_a; 0 either)", choices=(-1, 0, 1), live=True),
    S("sat_demand", "float_list", [], "steps: [Kr, taui, limit]: the embedded drive demand "
      "Kr·(n_f − n_m + i2/taui) + max(f_a, 0) at the limit marks a step as a re-split ([] = off)",
      live=True),
)

JOINT_RULE = (
    S("rule", "str", REQUIRED, "joint decision rule (rotor)", choices=("vector", "nis")),
    S("param", "str_list", [], "vector: the estimated parameters (>= 2) decided on jointly"),
    S("label", "str", "", "human name in the status name and messages", default_text="by fault"),
    S("unit", "str", "", "unit (messages)"),
    S("C", "float", REQUIRED, "threshold on ‖z‖ (vector) or on the mean NIS (nis)", min=0.0, live=True),
    S("window", "int", 20, "nis: samples averaged", min=1, live=True),
    S("on_count", "int", 1, "consecutive exceedances that raise the alarm", min=1, live=True),
    S("off_count", "int", 1, "consecutive non-exceedances that clear it", min=1, live=True),
    S("warn_fraction", "float", 0.8, "WARN above this fraction of C", min=0.0, live=True),
    S("warmup", "float", 0.1, "no alarm (nor WARN) within this time of the first estimate",
      unit="s", min=0.0, live=True),
    S("inhibit", "str_list", [], "faults (listed earlier) whose alarm or WARN blocks this one's start",
      live=True),
)

DETECTOR_TOP = (
    S("preset", "str", "", "a detector file in `config/` whose values are defaults",
      default_text="— (shipped `detector_ekf_nl.yaml` if no thresholds are given)"),
    S("faults", "str_list", ["actuator_current", "position_sensor"], "the monitored faults, one "
      "status each; per fault `<fault>.<setting>` (below)"),
)

# ============================================================================== node level
SCHED = (
    S("executor", "str", "lean", "`lean`: one wait set built once, callbacks dispatched directly; "
      "`single`: rclpy's SingleThreadedExecutor", choices=("lean", "single")),
    S("sched_priority", "int", 0, "0: normal scheduler; 1–99: every thread of the process runs "
      "SCHED_FIFO at this priority", min=0, max=99),
    S("cpu_affinity", "int_list", [], "CPU numbers the process's threads may run on (`[]`: unchanged)",
      min=0),
    S("intra_process", "bool", True, "the composed `pair` only: hand each estimate to the detector "
      "of the process before publishing it; ignored standalone"),
)

INPUT = (
    S("input_timeout", "float", 5.0, "`<node>: input` turns WARN when no message arrived on an "
      "input topic for this long (since start or the last one)", unit="s", min=0.0, min_open=True),
)

_TOPIC = "a non-empty string"
DETECTOR_NODE = (
    S("estimate_topic", "str", "fdi/estimate", "estimates to decide on", expect=_TOPIC),
    S("diagnostics_topic", "str", "/diagnostics", "the diagnostic_updater-style statuses (one per "
      "fault, every `diagnostics_period` and at once on a level change)", expect=_TOPIC),
    S("status_topic", "str", "fdi/status", "every decision, one DiagnosticArray per estimate "
      "(stamp = the estimate's), and STALE while none arrive", expect=_TOPIC),
    S("hardware_id", "str", "industrial_actuator", "`hardware_id` of the statuses", expect=_TOPIC),
    S("diagnostics_period", "float", 1.0, "period of the `/diagnostics` statuses (node clock; each "
      "carries the worst level since the previous periodic publication)", unit="s", min=0.0,
      min_open=True),
    S("stale_timeout", "float", 1.0, "node-clock time without an estimate before the statuses go "
      "STALE", unit="s", min=0.0, min_open=True, live=True),
    S("stale_period", "float", 1.0, "time between repeated STALE messages on `status_topic`", unit="s",
      min=0.0, min_open=True, live=True),
    S("qos_depth", "int", 1000, "keep-last depth of the estimate subscription and the publishers", min=1),
    S("raw_cdr", "bool", True, "subscribe the estimates raw and publish the statuses as CDR bytes "
      "written in Python; false: rclpy's typed messages"),
    S("take_all", "bool", False, "per executor wake, handle every estimate already queued"),
    S("allow_reset", "bool", True, "serve `~/reset` (clears the decision state; every reset is an "
      "event on /diagnostics and in the log); false: the service refuses"),
    *INPUT,
    *SCHED,
)

ESTIMATOR_NODE = (
    S("measurement_topic", "str", "actuator/joint_states", "measurements (JointState)", expect=_TOPIC),
    S("command_topic", "str", "actuator/speed_command", "speed commands (JointState)", expect=_TOPIC),
    S("estimate_topic", "str", "fdi/estimate", "estimates published", expect=_TOPIC),
    S("diagnostics_topic", "str", "/diagnostics", "the node's status", expect=_TOPIC),
    S("hardware_id", "str", "industrial_actuator", "`hardware_id` of the statuses", expect=_TOPIC),
    S("qos_depth", "int", 1000, "keep-last depth of the subscriptions and the estimate publisher "
      "(rotor: 10000)", min=1),
    S("pairing_timeout", "float", 0.1, "command silence (steady clock) after which a measurement is "
      "paired with the latest earlier command (held)", unit="s", min=0.0, min_open=True),
    S("time_jump_threshold", "float", 0.5, "a stamp this far before the previous one resets the "
      "filter (looped bag)", unit="s", min=0.0, min_open=True),
    S("diagnostics_period", "float", 1.0, "period of the `filter` and `input` statuses on "
      "`/diagnostics` (steady clock; also at once on a level change, each carrying the worst "
      "level since the previous periodic publication)", unit="s", min=0.0, min_open=True),
    S("stats_window", "int", 100, "samples of the rate/NIS/compute statistics", min=1),
    S("publish_states", "bool", True, "include the states' means/σ in `fdi/estimate` (rotor: false)"),
    S("publish_every", "int", 1, "publish the first and then every k-th estimate (rotor: 4)", min=1),
    S("take_all", "bool", False, "per executor wake, take every queued message (rotor: true)"),
    S("raw_cdr", "bool", True, "publish `fdi/estimate` as CDR bytes written in Python; read the "
      "actuator's JointStates from their CDR bytes"),
    S("allow_reset", "bool", True, "serve `~/reset` (restarts the filter); false: the service refuses"),
    *INPUT,
    *SCHED,
)

REPLAY_NODE = (
    S("bag", "str", "", "bag directory or `.mcap`/`.db3` file, or a shipped set name (`set4`)",
      default_text="—"),
    S("rate", "float", 1.0, "playback speed (10.0 = ten times real time)", min=0.0, min_open=True),
    S("start_offset", "float", 0.0, "bag time to skip", unit="s", min=0.0),
    S("loop", "bool", False, "replay forever (the estimator resets on the backwards jump)"),
    S("topics", "str_list", [""], "topics to replay (empty: all)", default_text="all"),
    S("publish_clock", "bool", False, "publish `/clock` from bag time before each message"),
    S("qos_depth", "int", 1000, "reliable keep-last depth of every publisher", min=1),
    S("wait_for_subscribers", "int", 0, "before the first message, wait until this many "
      "subscribers are matched on each of `wait_topics`", min=0),
    S("wait_topics", "str_list", ["actuator/joint_states", "actuator/speed_command"],
      "topics the wait applies to (those in the bag)"),
    S("wait_for_pipeline", "bool", False, "before the first message, also wait until an "
      "estimator in this namespace reports on `/diagnostics` a consumer of its estimates "
      "(`estimate_subscribers` >= 1 or the pair's in-process handoff) and a matched publisher "
      "on each of its inputs this replay publishes (`<topic>.publishers` >= 1), so no sample "
      "is lost at the start between replay, estimator and detector"),
    S("wait_timeout", "float", 30.0, "wait limit, then exit 3", unit="s", min=0.0, min_open=True),
    S("progress_period", "float", 1.0, "time between progress log lines (0 = off)", unit="s", min=0.0),
    S("max_unacked", "int", 0, "flow control (0 = off): after this many messages wait until the "
      "reliable subscribers acknowledged all", min=0),
    S("ack_timeout", "float", 5.0, "longest flow-control wait or pacing hold", unit="s", min=0.0,
      min_open=True),
    S("pace_topic", "str", "", "pacing (empty = off): hold while this topic's latest header stamp is "
      "more than `max_ahead` behind"),
    S("pace_type", "str", "diagnostic_msgs/msg/DiagnosticArray", "message type of `pace_topic`"),
    S("max_ahead", "float", 1.0, "bag time the replay may run ahead of `pace_topic`", unit="s",
      min=0.0, min_open=True),
    *[p for p in SCHED if p.name in ("sched_priority", "cpu_affinity")],
)

#: the fleet node's per-actuator settings described here (the others: docs/FLEET.md)
FLEET_ACTUATOR = (
    S("joint_states_topic", "str", "", "`sensor_msgs/JointState` topic of the actuator's joints; "
      "one subscription per distinct topic, each a stream of its own (pairing, loss accounting, "
      "STALE, per-sample `fdi/status` message)", default_text="the node's `joint_states_topic`"),
)

#: the node schemas by node (docs tables, descriptors)
NODES = {"replay": REPLAY_NODE, "estimator": ESTIMATOR_NODE, "detector": DETECTOR_NODE}


# ============================================================================== docs
def markdown_table(schema, prefix: str = "") -> str:
    rows = ["| parameter | type | default | range | unit | changeable | meaning |",
            "|---|---|---|---|---|---|---|"]
    for p in schema:
        rng = p.range_text().replace("|", "\\|")
        rows.append(f"| `{prefix}{p.name}` | {p.type} | {p.default_shown()} | {rng} | {p.unit} | "
                    f"{'live' if p.live else 'start-up'} | {p.description} |")
    return "\n".join(rows)


#: the generated blocks of docs/NODES.md: marker name -> (schema, name prefix)
DOC_TABLES = {
    "replay": (REPLAY_NODE, ""),
    "estimator": (ESTIMATOR_NODE, ""),
    "estimator_core": (ESTIMATOR, ""),
    "plant_actuator": (PLANT_ACTUATOR, "plant."),
    "detector": (DETECTOR_NODE, ""),
    "detector_top": (DETECTOR_TOP, ""),
    "fault_rule": (FAULT_RULE, "<fault>."),
    "joint_rule": (JOINT_RULE, "<fault>."),
    "fleet_actuator": (FLEET_ACTUATOR, "<actuator>."),
}


def render_docs(text: str) -> str:
    """``text`` with every ``<!-- params:NAME -->`` … ``<!-- /params:NAME -->`` block
    replaced by the table of that schema."""
    import re

    for key, (schema, prefix) in DOC_TABLES.items():
        pat = re.compile(rf"(<!-- params:{key} -->\n).*?(<!-- /params:{key} -->)", re.S)
        text = pat.sub(lambda m: m.group(1) + markdown_table(schema, prefix) + "\n" + m.group(2), text)
    return text


def main(argv=None) -> int:
    import argparse
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m fdi_ros.params",
                                 description="regenerate or check the parameter tables of docs/NODES.md")
    ap.add_argument("file", nargs="?", default="docs/NODES.md")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help="rewrite the tables in place")
    g.add_argument("--check", action="store_true", help="exit 1 if the tables are not current")
    a = ap.parse_args(argv)
    path = Path(a.file)
    try:
        old = path.read_text()
    except OSError as e:
        print(f"params: error: cannot read {path}: {e.strerror}", file=sys.stderr)
        return 2
    new = render_docs(old)
    if a.write:
        if new != old:
            path.write_text(new)
        return 0
    if new != old:
        print(f"params: {path}: parameter tables are not current (python -m fdi_ros.params --write {path})",
              file=sys.stderr)
        return 1
    if a.check:
        return 0
    print(new)
    return 0
