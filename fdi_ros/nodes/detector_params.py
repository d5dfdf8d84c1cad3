"""The detector node's parameters: node-level keys, the detector built from the rest, live changes.

One place for everything the ``detector`` node reads from ROS parameters. Node-level keys are
``NODE_PARAMS`` (the schema ``fdi_ros.params.DETECTOR_NODE``, checked by
``check_node_params``); every other parameter is a key of the detector YAML written by ``fdi
calibrate`` (``faults``, ``<fault>.C``, ``.rule``, …), handed to ``detector_from_dict`` with
the shipped file named by ``preset`` supplying defaults (``build_detector``; nothing given at
all: the calibration of ``DEFAULT_PRESET``). ``declare_rules`` declares every rule setting in
effect with its schema descriptor so ``ros2 param get/set`` reach it; ``live_change`` is the
run-time rule: rule settings and ``stale_timeout``/``stale_period`` are validated by the
start-up code (the whole configuration rebuilt) and the decision state carried over to the
new detector (``transplant``); every other parameter applies at start-up only.
"""
from __future__ import annotations

from .. import params as _schema
from ._common import (HELPER_PARAMS, PAIR_PARAMS, SCHED_PARAMS, StartupError, all_params,
                      check_pair_params, check_sched_params, declare, descriptor, plain,
                      set_descriptor)

PROG = "detector"
DEFAULT_PRESET = "detector_ekf_nl"

#: node-level parameters and their defaults (the schema: fdi_ros.params.DETECTOR_NODE)
NODE_PARAMS = {p.name: p.default for p in _schema.DETECTOR_NODE if p.name not in HELPER_PARAMS}
assert set(SCHED_PARAMS) | set(PAIR_PARAMS) <= set(NODE_PARAMS)
NODE_SPECS = _schema.by_name(_schema.DETECTOR_NODE)
_KNOWN_TOP = {"preset", "faults"}
#: the node-level keys that may change at run time
LIVE_NODE = ("stale_timeout", "stale_period")


class ChangeRefused(Exception):
    """A run-time parameter change refused; ``str()`` is the reason ``ros2 param set`` shows."""


def build_detector(params: dict, logger=None):
    """(detector, merged configuration) from the node's non-node-level parameters, the preset
    file's values as defaults; StartupError naming the parameter otherwise."""
    from ..detection.detector import FAULTS, DetectorConfigError
    from ..detection.joint import detector_from_dict
    from ._common import load_preset

    preset = params.get("preset", "")
    merged = {}
    if preset:
        if not isinstance(preset, str):
            raise StartupError(f"preset: expected the name of a detector file, got {preset!r}")
        merged = load_preset(PROG, preset, "detector")
    merged.update(params)
    if not any(k == "faults" or "." in k for k in merged):
        # nothing given at all: the shipped calibration of the default estimator preset
        try:
            merged = dict(load_preset(PROG, DEFAULT_PRESET, "detector"), **params)
        except StartupError:
            raise StartupError("no fault thresholds given: pass the detector file written by "
                               "'fdi calibrate' with --params-file, or -p preset:=<detector file>") from None
        if logger is not None:
            logger.info(f"no thresholds given: using the shipped {DEFAULT_PRESET}.yaml")
    try:
        det = detector_from_dict(merged)   # Detector, or CompositeDetector for joint rules
    except DetectorConfigError as e:
        raise StartupError(f"invalid detector parameter: {e}") from None
    faults = {r.fault for r in det.rules}
    extra = sorted(k for k in merged
                   if k.split(".", 1)[0] not in faults | _KNOWN_TOP | set(FAULTS) | set(NODE_PARAMS))
    if extra and logger is not None:
        logger.warning(f"parameters not used by the detector: {extra}")
    return det, merged


def check_node_params(p: dict) -> None:
    """Check (and normalise in place) the node-level values; StartupError naming the key."""
    for k, spec in NODE_SPECS.items():
        if k not in p or k in ("sched_priority", "cpu_affinity", "executor", "intra_process"):
            continue
        try:
            p[k] = _schema.check(spec, p[k], f"parameter '{k}'")
        except _schema.ParamError as e:
            raise StartupError(str(e)) from None
        if spec.expect == "a non-empty string" and not p[k]:
            raise StartupError(f"parameter '{k}': must be a non-empty string, got {p[k]!r}")
    check_sched_params(p)
    check_pair_params(p)


def declare_params(node) -> tuple:
    """Declare and check the node's parameters → (node-level dict, detector, its
    configuration without the node-level keys). Node-level keys of a preset file apply
    unless set explicitly."""
    p = {k: declare(node, k, v) for k, v in NODE_PARAMS.items()}
    det, merged = build_detector(all_params(node, exclude=NODE_PARAMS), node.get_logger())
    overrides = getattr(node, "_parameter_overrides", {})
    for k in NODE_PARAMS:
        if k in merged and k not in overrides:
            p[k] = merged[k]
    check_node_params(p)
    return p, det, {k: v for k, v in merged.items() if k not in NODE_PARAMS}


def summary(det, p: dict) -> str:
    """The start-up log line: each fault's parameter, rule and threshold, and the topics."""
    return ("faults " + ", ".join(f"{r.fault} ({r.param}, {r.rule} "
                                  f"{r.h if r.rule == 'cusum' else r.C:g})" for r in det.rules)
            + f"; {p['estimate_topic']} -> {p['status_topic']} (every decision), "
              f"{p['diagnostics_topic']} (every {p['diagnostics_period']:g} s and on level changes)")


def rule_spec(det, name: str):
    """The schema entry of a rule setting ``<fault>.<key>`` of the detector ``det`` (None if
    ``name`` is not one)."""
    from ..detection.joint import JointRule

    if "." not in name:
        return None
    fault, key = name.split(".", 1)
    for r in det.rules:
        if r.fault == fault:
            return _schema.by_name(_schema.JOINT_RULE if isinstance(r, JointRule)
                                   else _schema.FAULT_RULE).get(key)
    return None


def declare_rules(node, det, config: dict) -> None:
    """Every rule setting in effect (preset and overrides) as a declared parameter of ``node``
    with its schema descriptor, so ``ros2 param get`` shows and ``set`` changes it."""
    from ..detection.joint import JointRule

    for k in ("preset", "faults"):
        if node.has_parameter(k):
            set_descriptor(node, k, descriptor(_schema.by_name(_schema.DETECTOR_TOP)[k]))
    effective = {}
    for r in det.rules:                # every setting of every fault, as in effect
        sch = _schema.JOINT_RULE if isinstance(r, JointRule) else _schema.FAULT_RULE
        for sp in sch:
            v = getattr(r, "params" if (sch is _schema.JOINT_RULE and sp.name == "param")
                        else sp.name, None)
            effective[f"{r.fault}.{sp.name}"] = list(v) if isinstance(v, tuple) else v
    effective.update(config)
    for name, v in sorted(effective.items()):
        spec = rule_spec(det, name)
        if spec is None or v is None or (isinstance(v, (list, tuple)) and not v):
            continue
        if node.has_parameter(name):
            set_descriptor(node, name, descriptor(spec))
        else:
            try:
                node.declare_parameter(name, v, descriptor(spec))
            except Exception as e:   # a value rclpy cannot hold (mixed list): not live
                node.get_logger().warning(f"parameter {name} not declared: {e}")


def live_change(det, config: dict, params) -> tuple:
    """A run-time change of the rclpy ``params`` → (new detector or None, its configuration,
    node-level changes, rule changes); the new detector has ``det``'s decision state. ChangeRefused with the
    reason when a value is invalid or the parameter applies at start-up only. Names that are
    neither (helper keys) are passed over, as rclpy accepts them."""
    from ..detection.detector import DetectorConfigError
    from ..detection.joint import detector_from_dict

    node_changes, rule_changes = {}, {}
    for prm in params:
        name, v = prm.name, plain(prm.value)
        if name in LIVE_NODE:
            try:
                node_changes[name] = _schema.check(NODE_SPECS[name], v, name)
            except _schema.ParamError as e:
                raise ChangeRefused(str(e)) from None
        elif rule_spec(det, name) is not None:
            rule_changes[name] = v
        elif name in config or name in NODE_SPECS:
            raise ChangeRefused(f"{name}: applies at start-up only")
    if not rule_changes:
        return None, config, node_changes, rule_changes
    cfg = dict(config, **rule_changes)
    try:
        new = detector_from_dict(cfg)
    except DetectorConfigError as e:
        raise ChangeRefused(str(e)) from None
    transplant(det, new)
    return new, cfg, node_changes, rule_changes


def transplant(old, new) -> None:
    """Carry the decision state of detector ``old`` over to ``new`` (the same faults, new
    settings): a live parameter change applies from the next sample without resetting."""
    from collections import deque

    from ..detection.detector import Detector

    if isinstance(old, Detector) and isinstance(new, Detector):
        new._st = old._st
        return
    op, np_ = getattr(old, "_plain", None), getattr(new, "_plain", None)
    if op is not None and np_ is not None:
        np_._st = op._st
    for f, st in getattr(old, "_st", {}).items():
        if f in getattr(new, "_st", {}):
            st.win = deque(st.win or (), maxlen=new._st[f].win.maxlen)
            new._st[f] = st
