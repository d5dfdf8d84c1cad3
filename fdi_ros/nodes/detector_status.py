"""The detector node's ``DiagnosticStatus`` messages: per decision, on /diagnostics, and STALE.

One status per fault, named ``"<node>: <label>"``, ``hardware_id`` from the parameter, level
OK / WARN / ERROR / STALE, with the numeric KeyValues ``estimate``, ``sigma``, ``threshold``
(the level on the estimate's own scale where the alarm starts), ``statistic``,
``statistic_threshold``, ``level``, ``onset`` and the rule's own values (``status_fields``;
``to_status`` makes rclpy's message, ``to_tuple`` what ``nodes.cdr.encode_array`` writes).
``diagnostics_statuses`` is the diagnostic_updater-style /diagnostics report: per fault the
*worst* level since the previous periodic publication with that episode's onset and peak
(``fdi_ros.status_throttle.StatusThrottle``), the node's counters, and a reset event named
in the message. ``stale_statuses``: every fault STALE with the reason, while no estimate
arrives (``offer_stale`` gives the throttle those STALE samples). The functions read the
node duck-typed (``prefix``, ``p``, ``epoch_ns``, ``rules``, ``last``, ``throttle``,
counters), so they run on any object with those attributes.
"""
from __future__ import annotations

import math

from ._common import fnum, key_values, level_bytes


def index_rules(det) -> dict:
    """fault → its first rule (the one whose settings a status reports)."""
    rules = {}
    for r in det.rules:
        rules.setdefault(r.fault, r)
    return rules


def status_fields(node, s, level=None, message=None) -> tuple:
    """(level, name, message, hardware_id, KeyValue pairs) of the fault status ``s``."""
    rule = node.rules.get(s.fault) or s
    kind = getattr(rule, "rule", "")
    lv = s.level if level is None else level
    # the level on the estimate's own scale where the alarm starts: C·σ (threshold,
    # rebase, vector; ± for two-sided rules), b + C (load_baseline: above the no-load baseline)
    if kind in ("load_baseline", "level", "offset") and math.isfinite(s.bound):
        bound = s.bound
    else:
        bound = s.threshold * s.sigma if kind in ("threshold", "rebase", "vector") else s.threshold
    onset = math.nan if s.onset is None else (node.epoch_ns or 0) / 1e9 + s.onset
    pairs = [("estimate", s.estimate), ("sigma", s.sigma), ("threshold", bound),
             ("statistic", s.statistic), ("statistic_threshold", s.threshold),
             ("level", str(lv)), ("onset", onset),
             ("param", s.param), ("rule", kind)]
    pairs += list(getattr(s, "values", {}).items())   # e.g. the ambiguity candidates
    return (lv, f"{node.prefix}: {s.label}", s.message if message is None else message,
            node.p["hardware_id"], pairs)


def to_status(fields):
    """rclpy's ``DiagnosticStatus`` of ``status_fields``' tuple."""
    from diagnostic_msgs.msg import DiagnosticStatus

    lv, name, message, hw, pairs = fields
    return DiagnosticStatus(level=level_bytes(lv), name=name, hardware_id=hw,
                            message=message, values=key_values(pairs))


def to_tuple(fields) -> tuple:
    """The status as ``nodes.cdr.encode_array`` takes it (values as strings)."""
    lv, name, message, hw, pairs = fields
    return (int(lv), name, message, hw, [(k, v if isinstance(v, str) else fnum(v)) for k, v in pairs])


def diagnostics_statuses(node, event: str) -> list:
    """The /diagnostics statuses: per fault offered to ``node.throttle`` so far (decided on,
    or STALE), the worst level since the previous periodic publication with its episode,
    ``event`` (a reset) leading the message."""
    common = [("foreign_estimates", str(node.foreign)), ("resets", str(node.resets)),
              ("last_reset", node.last_reset), ("samples_total", str(node.n))]
    sts = []
    th = node.throttle
    for r in node.rules.values():
        if r.fault not in th:
            continue
        lv, msg, extra = th.report(r.fault)
        s = node.last.get(r.fault) or placeholder(r, msg)
        _, name, _, hw, pairs = status_fields(node, s, lv)
        pairs = [(k, str(lv) if k == "level" else v) for k, v in pairs]
        pairs += extra + [("last_stamp", s.t + (node.epoch_ns or 0) / 1e9)] + common
        sts.append(to_status((lv, name, (event + "; " + msg) if event else msg, hw, pairs)))
    return sts


def placeholder(rule, text: str):
    """A STALE ``FaultStatus`` of ``rule`` before its first decision (values NaN)."""
    from ..detection.detector import STALE, FaultStatus

    return FaultStatus(rule.fault, rule.label, rule.param, STALE, False, math.nan, math.nan,
                       math.nan, rule.h if getattr(rule, "rule", "") == "cusum" else rule.C,
                       None, text, math.nan)


def offer_stale(node, t: float, text: str) -> bool:
    """A STALE sample (stamp ``t``, node clock; message ``text``) of every fault to
    ``node.throttle``; True when a level changed (publish /diagnostics now)."""
    from ..detection.detector import STALE

    changed = False
    for r in node.rules.values():
        changed |= node.throttle.offer(r.fault, STALE, t, message=text)
    return changed


def stale_text(age: float, n: int) -> str:
    """The STALE message after ``age`` s without an estimate (``n`` received so far)."""
    return f"no estimate received for {age:.1f} s" if n else "no estimate received yet"


def stale_statuses(node, text: str) -> list:
    """Every fault's status at level STALE with message ``text`` (its last decision's values,
    NaN before the first)."""
    from ..detection.detector import STALE

    sts = []
    for r in node.det.rules:
        s = node.last.get(r.fault) or placeholder(r, text)
        sts.append(to_status(status_fields(node, s, level=STALE, message=text)))
    return sts
