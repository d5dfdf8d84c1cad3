"""The ``detector`` node: fault decisions (``Detector``) on the estimates, diagnostic_updater style.

Thresholds and decision-rule settings come from the detector YAML written by ``fdi
calibrate`` (``faults: [actuator_current, position_sensor]``, ``<fault>.C``, ``.rule``, …;
exactly what :meth:`Detector.from_dict` accepts, plus the rotor's joint rules ``vector`` and
``nis`` of :mod:`fdi_ros.detection.joint`, e.g. ``config/rotor_detector.yaml`` with statuses
``"<node>: unbalance"`` / ``"<node>: bearing"``; ``preset`` names a shipped file whose
values are defaults) plus the node-level keys of ``fdi_ros.params.DETECTOR_NODE``.

Two outputs, one ``DiagnosticStatus`` per fault named ``"<node>: actuator current"`` /
``"<node>: position sensor"`` (``<node>`` = the fully qualified node name without the
leading slash), ``hardware_id`` from the parameter, level OK / WARN approaching / ERROR
detected / STALE:

- ``status_topic`` (relative, ``fdi/status``): every decision, one ``DiagnosticArray`` per
  estimate with ``header.stamp`` = the estimate's stamp and the numeric KeyValues
  ``estimate``, ``sigma``, ``threshold``, ``statistic``, ``statistic_threshold``, ``level``,
  ``onset``; STALE statuses every ``stale_period`` while no estimate arrives for
  ``stale_timeout`` (node clock). For tools that want every sample (and the offline-equality
  tests).
- ``/diagnostics`` as diagnostic_updater publishes: every ``diagnostics_period`` (node clock,
  so sim time under ``use_sim_time``; stamps from the node clock) and at once when a
  reported level rises or the decision state is reset. Each status carries the *worst* level
  since the previous periodic report with that episode's onset and peak
  (``_common.WorstLatch``), so an alarm of one sample is never lost to a 1 Hz reader.

Rule settings (``<fault>.*``) and ``stale_timeout``/``stale_period`` can be changed at run
time (``ros2 param set``): the new values are validated by the same code as at start-up
(``detector_from_dict`` on the whole configuration; refused with the reason otherwise) and
used from the next sample on, the decision state kept; every other parameter is read-only.
An estimate flagged ``reset``, a new ``epoch_ns`` (a restarted filter) or a stamp going back
resets the decision state, but only when it comes from the publisher followed so far (the
next DDS publication sequence number) or after that one fell silent: another publisher's
estimates of another timeline are not followed and counted (``foreign_estimates``), so they
cannot cut a real alarm short. ``~/reset`` (``std_srvs/Trigger``, behind ``allow_reset``)
clears the decision state; every reset is logged and shown on /diagnostics at once.
"""
from __future__ import annotations

import math
import sys

from .. import params as _schema
from ._common import (HELPER_PARAMS, PAIR_PARAMS, SCHED_PARAMS, LocalCopies, StartupError,
                      WorstLatch, all_params, apply_sched, check_pair_params, check_sched_params,
                      decode_estimate, decode_estimate_cdr, declare, decoded_estimate, descriptor,
                      fnum, input_subscription, key_values, level_bytes, ns_stamp, reset_service,
                      run_node, set_descriptor, stamp_ns, status_prefix, warn_unapplied_sections)
from .cdr import encode_array

PROG = "detector"

#: a state-resetting estimate (reset flag, new epoch, stamp back) from a publisher other than
#: the one followed is followed only once that one has been silent this long (steady clock)
FOREIGN_SILENCE = 0.25

#: node-level parameters and their defaults (the schema: fdi_ros.params.DETECTOR_NODE)
NODE_PARAMS = {p.name: p.default for p in _schema.DETECTOR_NODE if p.name not in HELPER_PARAMS}
assert set(SCHED_PARAMS) | set(PAIR_PARAMS) <= set(NODE_PARAMS)
_NODE_SPECS = _schema.by_name(_schema.DETECTOR_NODE)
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


def _rule_spec(det, name: str):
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


def _node_class():
    import time

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    class DetectorNode(Node):
        PARAM_SCHEMA = _schema.DETECTOR_NODE

        def __init__(self, argv=None):
            super().__init__("detector", automatically_declare_parameters_from_overrides=True)
            warn_unapplied_sections(self, argv)
            p = {k: declare(self, k, v) for k, v in NODE_PARAMS.items()}
            self.det, merged = build_detector(all_params(self, exclude=NODE_PARAMS), self.get_logger())
            overrides = getattr(self, "_parameter_overrides", {})
            for k in NODE_PARAMS:   # node-level keys of a preset file, unless set explicitly
                if k in merged and k not in overrides:
                    p[k] = merged[k]
            self._check_node_params(p)
            self.p = p
            self.config = {k: v for k, v in merged.items() if k not in NODE_PARAMS}
            self._declare_rules()
            self.prefix = status_prefix(self)
            self.qos = qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                                        history=HistoryPolicy.KEEP_LAST)
            self.pub = self.create_publisher(DiagnosticArray, p["status_topic"], qos)
            self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], qos)
            self.copies = None       # the pair's intra-process handoff (take_local)
            self._handle = self.on_raw_estimate if p["raw_cdr"] else self.on_estimate
            self._taking = False
            self.sub = input_subscription(self, DiagnosticArray, p["estimate_topic"],
                                          self._on_msg if p["take_all"] else self._handle,
                                          qos, raw=p["raw_cdr"])
            self._index_rules()
            self.last_rx = self.get_clock().now()
            self.last_stamp = None
            self.epoch_ns = None
            self.source = None       # "local" (the pair's handoff) or "dds": the publisher followed
            self.last_seq = None     # its last DDS publication sequence number
            self.last_rx_steady = None
            self.foreign = 0         # estimates of another publisher's timeline, not followed
            self.resets = 0
            self.last_reset = ""
            self._event = ""         # a reset to show in the next /diagnostics publication
            self.latch = WorstLatch()
            self.last = {}          # fault -> last FaultStatus
            self.stale = False
            self.last_stale_pub = None
            self.n = 0
            self.create_timer(min(p["stale_timeout"] / 10, 0.1), self.on_timer)
            self.create_timer(p["diagnostics_period"], self.on_period)   # node clock (sim time)
            reset_service(self, self.on_reset)
            self.add_on_set_parameters_callback(self._on_set)
            self.sched = apply_sched(p["sched_priority"], p["cpu_affinity"], self.get_logger())
            self.executor_kind = p["executor"]
            self.get_logger().info(
                "faults " + ", ".join(f"{r.fault} ({r.param}, {r.rule} "
                                      f"{r.h if r.rule == 'cusum' else r.C:g})" for r in self.det.rules)
                + f"; {p['estimate_topic']} -> {p['status_topic']} (every decision), "
                  f"{p['diagnostics_topic']} (every {p['diagnostics_period']:g} s and on level changes)")

        # ------------------------------------------------------------ parameters
        @staticmethod
        def _check_node_params(p):
            for k, spec in _NODE_SPECS.items():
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

        def _declare_rules(self):
            """Every rule setting in effect (preset and overrides) as a declared parameter with
            its schema descriptor, so ``ros2 param get`` shows and ``set`` changes it."""
            for k in ("preset", "faults"):
                if self.has_parameter(k):
                    set_descriptor(self, k, descriptor(_schema.by_name(_schema.DETECTOR_TOP)[k]))
            from ..detection.joint import JointRule

            effective = {}
            for r in self.det.rules:           # every setting of every fault, as in effect
                sch = _schema.JOINT_RULE if isinstance(r, JointRule) else _schema.FAULT_RULE
                for sp in sch:
                    v = getattr(r, "params" if (sch is _schema.JOINT_RULE and sp.name == "param")
                                else sp.name, None)
                    effective[f"{r.fault}.{sp.name}"] = list(v) if isinstance(v, tuple) else v
            effective.update(self.config)
            for name, v in sorted(effective.items()):
                spec = _rule_spec(self.det, name)
                if spec is None or v is None or (isinstance(v, (list, tuple)) and not v):
                    continue
                if self.has_parameter(name):
                    set_descriptor(self, name, descriptor(spec))
                else:
                    try:
                        self.declare_parameter(name, v, descriptor(spec))
                    except Exception as e:   # a value rclpy cannot hold (mixed list): not live
                        self.get_logger().warning(f"parameter {name} not declared: {e}")

        def _on_set(self, params):
            """Live changes: validated by the start-up code, applied from the next sample."""
            from ..detection.detector import DetectorConfigError
            from ..detection.joint import detector_from_dict
            from ._common import plain

            node_changes, rule_changes = {}, {}
            for prm in params:
                name, v = prm.name, plain(prm.value)
                if name in ("stale_timeout", "stale_period"):
                    try:
                        node_changes[name] = _schema.check(_NODE_SPECS[name], v, name)
                    except _schema.ParamError as e:
                        return SetParametersResult(successful=False, reason=str(e))
                elif _rule_spec(self.det, name) is not None:
                    rule_changes[name] = v
                elif name in self.config or name in _NODE_SPECS:
                    return SetParametersResult(successful=False,
                                               reason=f"{name}: applies at start-up only")
            det = None
            if rule_changes:
                cfg = dict(self.config, **rule_changes)
                try:
                    det = detector_from_dict(cfg)
                except DetectorConfigError as e:
                    return SetParametersResult(successful=False, reason=str(e))
                transplant(self.det, det)
                self.det, self.config = det, cfg
                self._index_rules()
            self.p.update(node_changes)
            if node_changes or rule_changes:
                self.get_logger().info("parameters changed at run time: " + ", ".join(
                    f"{k}={v!r}" for k, v in {**node_changes, **rule_changes}.items()))
            return SetParametersResult(successful=True)

        def _index_rules(self):
            self._rules = {}
            for r in self.det.rules:     # the first rule of each fault, as before
                self._rules.setdefault(r.fault, r)

        def _name(self, label):
            return f"{self.prefix}: {label}"

        # ------------------------------------------------------------ input
        def _on_msg(self, m, info=None):
            """take_all: this message, then every one already queued (at most qos_depth)."""
            self._handle(m, info)
            if self._taking:
                return
            self._taking = True
            sub = self.sub
            try:
                for _ in range(self.p["qos_depth"]):
                    try:
                        with sub.handle:
                            got = sub.handle.take_message(sub.msg_type, sub.raw)
                    except Exception:  # rclpy internals changed: one message per wake
                        return
                    if got is None:
                        return
                    self._handle(got[0], got[1] if len(got) > 1 else None)
            finally:
                self._taking = False

        def take_local(self):
            """The composed pair's intra-process handoff: the estimator of this process calls
            ``on_local_result`` with each estimate's result before it encodes and publishes it,
            then ``copies.add`` with the bytes it publishes. The DDS subscription is replaced
            by a raw one that skips the copies of those (``LocalCopies``) and handles every
            other publisher's estimates as before."""
            self.copies = LocalCopies(self.p["qos_depth"])
            self.destroy_subscription(self.sub)
            self._handle = self._from_dds
            self.sub = input_subscription(self, DiagnosticArray, self.p["estimate_topic"],
                                          self._on_msg if self.p["take_all"] else self._handle,
                                          self.qos, raw=True)
            return self

        def on_local_result(self, sec, nanosec, result, epoch_ns):
            """An estimate handed over in the process: decided on as its message would be
            (``decoded_estimate``), published."""
            dec = decoded_estimate(sec, nanosec, result, epoch_ns)
            out = self._decide(dec, "local", None)
            if out is not None:
                self._publish(dec[0], out)

        def _from_dds(self, buf, info=None):
            if not self.copies.is_local(buf):
                self._bytes(buf, info)

        def _bytes(self, buf, info=None):
            if self.p["raw_cdr"]:
                self.on_raw_estimate(buf, info)
            else:                    # the typed path: rclpy's deserialiser, as a typed subscription
                from rclpy.serialization import deserialize_message
                self.on_estimate(deserialize_message(buf, DiagnosticArray), info)

        def on_raw_estimate(self, buf, info=None):
            """raw_cdr: the estimate parsed from its CDR bytes (rclpy's deserialiser if they
            do not parse), the statuses published as CDR bytes."""
            dec = decode_estimate_cdr(buf)
            if dec is False:
                from rclpy.serialization import deserialize_message
                msg = deserialize_message(bytes(buf), DiagnosticArray)
                dec = decode_estimate(msg)
            if dec is None:
                return
            out = self._decide(dec, "dds", _seq(info))
            if out is not None:
                self._publish(dec[0], out)

        def on_estimate(self, msg, info=None):
            dec = decode_estimate(msg)
            if dec is None:
                return
            out = self._decide(dec, "dds", _seq(info))
            if out is not None:
                self._publish(dec[0], out)

        # ------------------------------------------------------------ deciding
        def _decide(self, dec, source, seq):
            t_ns, est, nis, reset, t, epoch_ns = dec
            now = time.monotonic()
            # a new filter run (its first estimates may be lost while a restarted estimator's
            # publisher matches, so the epoch is the reliable sign) or time going back
            why = ("filter restarted (reset flag)" if reset else
                   "new filter run (epoch)" if epoch_ns != self.epoch_ns else
                   "stamp went back" if self.last_stamp is not None and t_ns < self.last_stamp else "")
            if why and self.epoch_ns is not None:
                same = source == self.source and (source == "local" or seq is None
                                                  or self.last_seq is None or seq == self.last_seq + 1)
                quiet = self.last_rx_steady is None or now - self.last_rx_steady >= FOREIGN_SILENCE
                if not (same or quiet):
                    self.foreign += 1
                    if self.foreign in (1, 10, 100) or self.foreign % 1000 == 0:
                        self.get_logger().warning(
                            f"estimate of another publisher's timeline ignored ({why}, epoch "
                            f"{epoch_ns}, stamp {t_ns / 1e9:.3f} s) while the followed one is live; "
                            f"{self.foreign} so far")
                    return None
            if why:
                if self.epoch_ns is not None:
                    self._note_reset(why, t_ns)
                self.det.reset()
            self.source, self.last_seq, self.last_rx_steady = source, seq, now
            self.last_stamp = t_ns
            self.last_rx = self.get_clock().now()
            self.n += 1
            self.epoch_ns = epoch_ns
            out = self.det.step(t, est, nis)
            ts = t_ns / 1e9
            rose = self.stale
            self.stale = False
            for s in out:
                self.last[s.fault] = s
                rose |= self.latch.update(s.fault, s.level, ts, s.statistic, s.estimate, s.message, s)
            if rose or self._event:
                self._pending_diag = True
            return out

        def _note_reset(self, why, t_ns=None):
            self.resets += 1
            at = f" at stamp {t_ns / 1e9:.3f} s" if t_ns is not None else ""
            self.last_reset = f"{why}{at}"
            self._event = f"decision state reset ({self.last_reset})"
            self.get_logger().info(f"decision state reset: {self.last_reset} ({self.resets} so far)")

        def on_reset(self, request, response):
            self.det.reset()
            self._note_reset("~/reset service call")
            self.publish_diagnostics()
            response.success = True
            response.message = "detector decision state reset"
            return response

        # ------------------------------------------------------------ publishing
        def _publish(self, t_ns, out):
            """The statuses of one decision at stamp ``t_ns`` on ``status_topic``: CDR bytes
            written in Python (raw_cdr) or rclpy's typed message; /diagnostics at once when a
            reported level rose or the state was reset."""
            if self.p["raw_cdr"]:
                sec, nsec = divmod(t_ns, 1_000_000_000)
                self.pub.publish(encode_array(sec, nsec, [self._status_tuple(s) for s in out]))
            else:
                arr = DiagnosticArray()
                arr.header.stamp = ns_stamp(t_ns)
                arr.status = [self._status(s) for s in out]
                self.pub.publish(arr)
            if getattr(self, "_pending_diag", False):
                self.publish_diagnostics()

        def publish_diagnostics(self, roll=False):
            """The /diagnostics statuses (diagnostic_updater style, node-clock stamp): per
            fault the worst level since the previous periodic report (``WorstLatch``)."""
            self._pending_diag = False
            sts = []
            common = [("foreign_estimates", str(self.foreign)), ("resets", str(self.resets)),
                      ("last_reset", self.last_reset), ("samples_total", str(self.n))]
            event = self._event
            self._event = ""
            for r in self.det.rules:
                s = self.last.get(r.fault)
                if self.stale or s is None:
                    continue
                lv, msg, extra = self.latch.report(r.fault)
                _, name, _, hw, pairs = self._status_fields(s, lv)
                pairs = [(k, str(lv) if k == "level" else v) for k, v in pairs]
                pairs += extra + [("last_stamp", s.t + (self.epoch_ns or 0) / 1e9)] + common
                sts.append(DiagnosticStatus(level=level_bytes(lv), name=name, hardware_id=hw,
                                            message=(event + "; " + msg) if event else msg,
                                            values=key_values(pairs)))
            if roll:
                self.latch.roll()
            if sts:
                arr = DiagnosticArray()
                arr.header.stamp = self.get_clock().now().to_msg()
                arr.status = sts
                self.diag_pub.publish(arr)

        def on_period(self):
            if self.stale:
                self._publish_stale(self.diag_pub, self._stale_text())
            else:
                self.publish_diagnostics(roll=True)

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
            rule = self._rules.get(s.fault) or s
            kind = getattr(rule, "rule", "")
            lv = s.level if level is None else level
            # the level on the estimate's own scale where the alarm starts: C·σ (threshold,
            # rebase, vector; ± for two-sided rules), b + C (load_baseline: above the no-load baseline)
            if kind in ("load_baseline", "level") and math.isfinite(s.bound):
                bound = s.bound
            else:
                bound = s.threshold * s.sigma if kind in ("threshold", "rebase", "vector") else s.threshold
            onset = math.nan if s.onset is None else (self.epoch_ns or 0) / 1e9 + s.onset
            pairs = [("estimate", s.estimate), ("sigma", s.sigma), ("threshold", bound),
                     ("statistic", s.statistic), ("statistic_threshold", s.threshold),
                     ("level", str(lv)), ("onset", onset),
                     ("param", s.param), ("rule", kind)]
            pairs += list(getattr(s, "values", {}).items())   # e.g. the ambiguity candidates
            return (lv, self._name(s.label), s.message if message is None else message,
                    self.p["hardware_id"], pairs)

        def _stale_text(self):
            age = (self.get_clock().now() - self.last_rx).nanoseconds / 1e9
            return (f"no estimate received for {age:.1f} s" if self.n else "no estimate received yet")

        def _publish_stale(self, pub, text, stamp=None):
            from ..detection.detector import STALE, FaultStatus

            sts = []
            for r in self.det.rules:
                s = self.last.get(r.fault) or FaultStatus(r.fault, r.label, r.param, STALE, False,
                                                          math.nan, math.nan, math.nan,
                                                          r.h if getattr(r, "rule", "") == "cusum" else r.C,
                                                          None, text, math.nan)
                sts.append(self._status(s, level=STALE, message=text))
            arr = DiagnosticArray()
            arr.header.stamp = (stamp or self.get_clock().now()).to_msg()
            arr.status = sts
            pub.publish(arr)

        def on_timer(self):
            now = self.get_clock().now()
            age = (now - self.last_rx).nanoseconds / 1e9
            if age < self.p["stale_timeout"]:
                return
            if self.stale and self.last_stale_pub is not None and \
                    (now - self.last_stale_pub).nanoseconds / 1e9 < self.p["stale_period"]:
                return
            text = self._stale_text()
            if not self.stale:
                self.get_logger().warning(f"no estimate for {age:.2f} s: statuses STALE")
                self._publish_stale(self.diag_pub, text, now)      # a level change: at once
            self.stale = True
            self.last_stale_pub = now
            self._publish_stale(self.pub, text, now)

    return DetectorNode


def _seq(info):
    """The DDS publication sequence number of a message's info (None if unknown)."""
    if not info:
        return None
    try:
        v = info["publication_sequence_number"]
    except (KeyError, TypeError, IndexError):
        v = getattr(info, "publication_sequence_number", None)
    return int(v) if v else None


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: _node_class()(argv))


if __name__ == "__main__":
    sys.exit(main())
