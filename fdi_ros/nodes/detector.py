"""The ``detector`` node: fault decisions (``Detector``) on the estimates, on ``/diagnostics``.

Thresholds and decision-rule settings come from the detector YAML written by ``fdi
calibrate`` (``faults: [actuator_current, position_sensor]``, ``<fault>.C``, ``.rule``, …;
exactly what :meth:`Detector.from_dict` accepts, plus the rotor's joint rules ``vector`` and
``nis`` of :mod:`fdi_ros.detection.joint`, e.g. ``config/rotor_detector.yaml`` with statuses
``"<node>: unbalance"`` / ``"<node>: bearing"``; ``preset`` names a shipped file whose
values are defaults) plus the node-level keys in ``NODE_PARAMS``. For every ``fdi/estimate``
message it publishes one ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` with
``header.stamp`` = the estimate's stamp and one ``DiagnosticStatus`` per fault, named
``"<node>: actuator current"`` / ``"<node>: position sensor"`` (``<node>`` is the fully
qualified node name without the leading slash), ``hardware_id`` from the parameter, the
level (OK / WARN approaching / ERROR detected) and numeric KeyValues ``estimate``, ``sigma``,
``threshold``, ``statistic``, ``statistic_threshold``, ``level``, ``onset``. When no estimate
arrived for ``stale_timeout`` seconds of the node clock, a timer publishes the statuses with
level STALE. An estimate flagged ``reset`` (filter restarted) or a stamp going backwards
resets the decision state.
"""
from __future__ import annotations

import math
import sys

from ._common import (PAIR_PARAMS, SCHED_PARAMS, LocalCopies, StartupError, all_params,
                      apply_sched, check_pair_params, check_sched_params, decode_estimate,
                      decode_estimate_cdr, declare, decoded_estimate, fnum, key_values,
                      level_bytes, ns_stamp, run_node, stamp_ns, status_prefix,
                      warn_unapplied_sections)
from .cdr import encode_array

PROG = "detector"

NODE_PARAMS = {
    "estimate_topic": "fdi/estimate",
    "diagnostics_topic": "/diagnostics",
    "hardware_id": "industrial_actuator",
    "stale_timeout": 1.0,
    "stale_period": 1.0,
    "qos_depth": 1000,
    # subscribe fdi/estimate raw and publish /diagnostics as CDR bytes written in Python
    # (nodes.cdr: the same messages without rclpy's per-message conversion, ≈ 0.4 ms less
    # per estimate; docs/PERFORMANCE.md); false: rclpy's typed messages
    "raw_cdr": True,
    # per executor wake, take every estimate already queued (one wake per batch instead of
    # one per message, as the estimator's take_all); config/rotor_detector.yaml sets it
    "take_all": False,
    # real-time set-up and spinning of the process (_common.SCHED_PARAMS): sched_priority,
    # cpu_affinity, executor
    **SCHED_PARAMS,
    # the composed pair's intra-process handoff (_common.PAIR_PARAMS; ignored standalone)
    **PAIR_PARAMS,
}
_KNOWN_TOP = {"preset", "faults"}
DEFAULT_PRESET = "detector_ekf_nl"


def build_detector(params: dict, logger=None):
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


def _node_class():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    class DetectorNode(Node):
        def __init__(self, argv=None):
            super().__init__("detector", automatically_declare_parameters_from_overrides=True)
            warn_unapplied_sections(self, argv)
            p = {k: declare(self, k, v) for k, v in NODE_PARAMS.items()}
            self.det, merged = build_detector(all_params(self, exclude=NODE_PARAMS), self.get_logger())
            overrides = getattr(self, "_parameter_overrides", {})
            for k in NODE_PARAMS:   # node-level keys of a preset file, unless set explicitly
                if k in merged and k not in overrides:
                    p[k] = merged[k]
            for k in ("estimate_topic", "diagnostics_topic", "hardware_id"):
                if not isinstance(p[k], str) or not p[k]:
                    raise StartupError(f"parameter '{k}': expected a non-empty string, got {p[k]!r}")
            for k in ("stale_timeout", "stale_period"):
                v = p[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
                    raise StartupError(f"parameter '{k}': expected a number > 0 (seconds), got {v!r}")
                p[k] = float(v)
            v = p["qos_depth"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise StartupError(f"parameter 'qos_depth': expected an integer >= 1, got {v!r}")
            for k in ("raw_cdr", "take_all"):
                if not isinstance(p[k], bool):
                    raise StartupError(f"parameter '{k}': expected true or false, got {p[k]!r}")
            check_sched_params(p)
            check_pair_params(p)
            self.p = p
            self.prefix = status_prefix(self)
            self.qos = qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                                        history=HistoryPolicy.KEEP_LAST)
            self.pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], qos)
            self.copies = None       # the pair's intra-process handoff (take_local)
            self._handle = self.on_raw_estimate if p["raw_cdr"] else self.on_estimate
            self._taking = False
            self.sub = self.create_subscription(DiagnosticArray, p["estimate_topic"],
                                                self._on_msg if p["take_all"] else self._handle,
                                                qos, raw=p["raw_cdr"])
            self._rules = {}
            for r in self.det.rules:     # the first rule of each fault, as before
                self._rules.setdefault(r.fault, r)
            self.last_rx = self.get_clock().now()
            self.last_stamp = None
            self.epoch_ns = None
            self.last = {}          # fault -> last FaultStatus
            self.stale = False
            self.last_stale_pub = None
            self.n = 0
            self.create_timer(min(p["stale_timeout"] / 10, 0.1), self.on_timer)
            self.sched = apply_sched(p["sched_priority"], p["cpu_affinity"], self.get_logger())
            self.executor_kind = p["executor"]
            self.get_logger().info(
                "faults " + ", ".join(f"{r.fault} ({r.param}, {r.rule} "
                                      f"{r.h if r.rule == 'cusum' else r.C:g})" for r in self.det.rules)
                + f"; {p['estimate_topic']} -> {p['diagnostics_topic']}")

        def _name(self, label):
            return f"{self.prefix}: {label}"

        def _on_msg(self, m):
            """take_all: this message, then every one already queued (at most qos_depth)."""
            self._handle(m)
            if self._taking:
                return
            self._taking = True
            sub = self.sub
            try:
                for _ in range(self.p["qos_depth"]):
                    try:
                        with sub.handle:
                            info = sub.handle.take_message(sub.msg_type, sub.raw)
                    except Exception:  # rclpy internals changed: one message per wake
                        return
                    if info is None:
                        return
                    self._handle(info[0])
            finally:
                self._taking = False

        def take_local(self):
            """The composed pair's intra-process handoff: the estimator of this process calls
            ``on_local_result`` with each estimate's result before it encodes and publishes it,
            then ``copies.add`` with the bytes it publishes. The DDS subscription is replaced
            by a raw one that skips the copies of those (``LocalCopies``) and handles every
            other publisher's estimates as before."""
            self.copies = LocalCopies(self.p["qos_depth"])
            topic = self.sub.topic_name
            self.destroy_subscription(self.sub)
            self._handle = self._from_dds
            self.sub = self.create_subscription(DiagnosticArray, topic,
                                                self._on_msg if self.p["take_all"] else self._handle,
                                                self.qos, raw=True)
            return self

        def on_local_result(self, sec, nanosec, result, epoch_ns):
            """An estimate handed over in the process: decided on as its message would be
            (``decoded_estimate``), /diagnostics published."""
            dec = decoded_estimate(sec, nanosec, result, epoch_ns)
            self._publish(dec[0], self._decide(dec))

        def _from_dds(self, buf):
            if not self.copies.is_local(buf):
                self._bytes(buf)

        def _bytes(self, buf):
            if self.p["raw_cdr"]:
                self.on_raw_estimate(buf)
            else:                    # the typed path: rclpy's deserialiser, as a typed subscription
                from rclpy.serialization import deserialize_message
                self.on_estimate(deserialize_message(buf, DiagnosticArray))

        def on_raw_estimate(self, buf):
            """raw_cdr: the estimate parsed from its CDR bytes (rclpy's deserialiser if they
            do not parse), the statuses published as CDR bytes."""
            dec = decode_estimate_cdr(buf)
            if dec is False:
                from rclpy.serialization import deserialize_message
                msg = deserialize_message(bytes(buf), DiagnosticArray)
                dec = decode_estimate(msg)
            if dec is None:
                return
            self._publish(dec[0], self._decide(dec))

        def _publish(self, t_ns, out):
            """The statuses of one decision at stamp ``t_ns``: CDR bytes written in Python
            (raw_cdr) or rclpy's typed message."""
            if self.p["raw_cdr"]:
                sec, nsec = divmod(t_ns, 1_000_000_000)
                self.pub.publish(encode_array(sec, nsec, [self._status_tuple(s) for s in out]))
            else:
                arr = DiagnosticArray()
                arr.header.stamp = ns_stamp(t_ns)
                arr.status = [self._status(s) for s in out]
                self.pub.publish(arr)

        def on_estimate(self, msg):
            dec = decode_estimate(msg)
            if dec is None:
                return
            self._publish(dec[0], self._decide(dec))

        def _decide(self, dec):
            t_ns, est, nis, reset, t, epoch_ns = dec
            # a new filter run (its first estimates may be lost while a restarted estimator's
            # publisher matches, so the epoch is the reliable sign) or time going back
            if reset or epoch_ns != self.epoch_ns or (self.last_stamp is not None and t_ns < self.last_stamp):
                self.det.reset()
            self.last_stamp = t_ns
            self.last_rx = self.get_clock().now()
            self.stale = False
            self.n += 1
            self.epoch_ns = epoch_ns
            out = self.det.step(t, est, nis)
            for s in out:
                self.last[s.fault] = s
            return out

        def _status(self, s, level=None, message=None):
            lv, name, message, hw, pairs = self._status_fields(s, level, message)
            return DiagnosticStatus(level=level_bytes(lv), name=name, hardware_id=hw,
                                    message=message, values=key_values(pairs))

        def _status_tuple(self, s):
            """The status as ``nodes.cdr.encode_array`` takes it (values as strings)."""
            lv, name, message, hw, pairs = self._status_fields(s)
            return (int(lv), name, message, hw,
                    [(k, v if isinstance(v, str) else fnum(v)) for k, v in pairs])

        def _status_fields(self, s, level=None, message=None):
            rule = self._rules[s.fault]
            lv = s.level if level is None else level
            # the level on the estimate's own scale where the alarm starts: C·σ (threshold,
            # rebase, vector; ± for two-sided rules), b + C (load_baseline: above the no-load baseline)
            if rule.rule in ("load_baseline", "level") and math.isfinite(s.bound):
                bound = s.bound
            else:
                bound = s.threshold * s.sigma if rule.rule in ("threshold", "rebase", "vector") else s.threshold
            onset = math.nan if s.onset is None else (self.epoch_ns or 0) / 1e9 + s.onset
            pairs = [("estimate", s.estimate), ("sigma", s.sigma), ("threshold", bound),
                     ("statistic", s.statistic), ("statistic_threshold", s.threshold),
                     ("level", str(lv)), ("onset", onset),
                     ("param", s.param), ("rule", rule.rule)]
            pairs += list(getattr(s, "values", {}).items())   # e.g. the ambiguity candidates
            return (lv, self._name(s.label), s.message if message is None else message,
                    self.p["hardware_id"], pairs)

        def on_timer(self):
            from ..detection.detector import STALE, FaultStatus

            now = self.get_clock().now()
            age = (now - self.last_rx).nanoseconds / 1e9
            if age < self.p["stale_timeout"]:
                return
            if self.stale and self.last_stale_pub is not None and \
                    (now - self.last_stale_pub).nanoseconds / 1e9 < self.p["stale_period"]:
                return
            if not self.stale:
                self.get_logger().warning(f"no estimate for {age:.2f} s: statuses STALE")
            self.stale = True
            self.last_stale_pub = now
            text = (f"no estimate received for {age:.1f} s" if self.n else "no estimate received yet")
            sts = []
            for r in self.det.rules:
                s = self.last.get(r.fault) or FaultStatus(r.fault, r.label, r.param, STALE, False,
                                                          math.nan, math.nan, math.nan,
                                                          r.h if r.rule == "cusum" else r.C,
                                                          None, text, math.nan)
                sts.append(self._status(s, level=STALE, message=text))
            arr = DiagnosticArray()
            arr.header.stamp = now.to_msg()
            arr.status = sts
            self.pub.publish(arr)

    return DetectorNode


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: _node_class()(argv))


if __name__ == "__main__":
    sys.exit(main())
