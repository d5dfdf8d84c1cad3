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
  so sim time under ``use_sim_time``; stamps from the node clock) and at once on every level
  change (STALE included) or reset of the decision state. Each status carries the *worst*
  level since the previous periodic publication with that episode's onset and peak
  (:class:`fdi_ros.status_throttle.StatusThrottle`), so an alarm of one sample is never lost
  to a 1 Hz reader; a drop is published at once with ``level_now`` and "now OK" in the
  message.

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

The node is the adapter: parameters in (``detector_params``), estimates in
(``detector_input``), ``Detector.step`` of the core, statuses out (``detector_status``).
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import params as _schema
from ..status_throttle import StatusThrottle
from ._common import (LocalCopies, apply_sched, decode_estimate, decoded_estimate,
                      input_subscription, ns_stamp, reset_service, run_node, status_prefix,
                      warn_unapplied_sections)
from .cdr import encode_array
from .detector_input import (FOREIGN_SILENCE, decode_raw, follows, foreign_text,  # noqa: F401
                             pub_seq, reset_reason, take_queued)
from .detector_params import (DEFAULT_PRESET, NODE_PARAMS, PROG, ChangeRefused,  # noqa: F401
                              build_detector, declare_params, declare_rules, live_change,
                              rule_spec, summary, transplant)
from .detector_status import (diagnostics_statuses, index_rules, offer_stale, stale_statuses,
                              stale_text, status_fields, to_status, to_tuple)


class Detector(Node):
    PARAM_SCHEMA = _schema.DETECTOR_NODE

    def __init__(self, argv=None):
        super().__init__("detector", automatically_declare_parameters_from_overrides=True)
        warn_unapplied_sections(self, argv)
        self.p, self.det, self.config = declare_params(self)
        p = self.p
        declare_rules(self, self.det, self.config)
        self.prefix = status_prefix(self)
        self.qos = qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                                    history=HistoryPolicy.KEEP_LAST)
        self.pub = self.create_publisher(DiagnosticArray, p["status_topic"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], qos)
        self.copies = None       # the pair's intra-process handoff (take_local)
        self._handle = self.on_raw_estimate if p["raw_cdr"] else self.on_estimate
        self._taking = False
        self._subscribe(p["raw_cdr"])
        self.rules = index_rules(self.det)
        self.last_rx = self.get_clock().now()
        self.last_stamp = self.epoch_ns = self.last_stale_pub = None
        # the publisher followed: "local" (the pair's handoff) or "dds", its last DDS
        # publication sequence number and arrival (steady clock)
        self.source = self.last_seq = self.last_rx_steady = None
        self.foreign = self.resets = self.n = 0   # foreign: estimates of another timeline
        self.last_reset = self._event = ""        # _event: a reset for the next /diagnostics
        self._pending_diag = self.stale = False
        # throttle: the /diagnostics levels (worst of the window); last: fault -> FaultStatus
        self.throttle, self.last = StatusThrottle(p["diagnostics_period"]), {}
        self.create_timer(min(p["stale_timeout"] / 10, 0.1), self.on_timer)
        self.create_timer(p["diagnostics_period"], self.on_period)   # node clock (sim time)
        reset_service(self, self.on_reset)
        self.add_on_set_parameters_callback(self._on_set)
        self.sched = apply_sched(p["sched_priority"], p["cpu_affinity"], self.get_logger())
        self.executor_kind = p["executor"]
        self.get_logger().info(summary(self.det, p))

    def _on_set(self, params):
        """Live changes: validated by the start-up code, applied from the next sample."""
        try:
            det, self.config, node_changes, rule_changes = live_change(self.det, self.config, params)
        except ChangeRefused as e:
            return SetParametersResult(successful=False, reason=str(e))
        if det is not None:
            self.det, self.rules = det, index_rules(det)
        self.p.update(node_changes)
        if node_changes or rule_changes:
            self.get_logger().info("parameters changed at run time: " + ", ".join(
                f"{k}={v!r}" for k, v in {**node_changes, **rule_changes}.items()))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ input
    def _subscribe(self, raw):
        self.sub = input_subscription(self, DiagnosticArray, self.p["estimate_topic"],
                                      self._on_msg if self.p["take_all"] else self._handle,
                                      self.qos, raw=raw)

    def _on_msg(self, m, info=None):
        """take_all: this message, then every one already queued (at most qos_depth)."""
        self._handle(m, info)
        if self._taking:
            return
        self._taking = True
        try:
            take_queued(self.sub, self._handle, self.p["qos_depth"])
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
        self._subscribe(True)
        return self

    def on_local_result(self, sec, nanosec, result, epoch_ns):
        """An estimate handed over in the process: decided on as its message would be."""
        self._decide(decoded_estimate(sec, nanosec, result, epoch_ns), "local", None)

    def _from_dds(self, buf, info=None):
        if not self.copies.is_local(buf):
            if self.p["raw_cdr"]:
                self.on_raw_estimate(buf, info)
            else:                # the typed path: rclpy's deserialiser, as a typed subscription
                from rclpy.serialization import deserialize_message
                self.on_estimate(deserialize_message(buf, DiagnosticArray), info)

    def on_raw_estimate(self, buf, info=None):
        """raw_cdr: the estimate parsed from its CDR bytes, the statuses published as CDR."""
        self._decide(decode_raw(buf), "dds", pub_seq(info))

    def on_estimate(self, msg, info=None):
        self._decide(decode_estimate(msg), "dds", pub_seq(info))

    # ------------------------------------------------------------ deciding
    def _decide(self, dec, source, seq):
        """One estimate (``decode_estimate``'s tuple; None: not one) decided on and published,
        unless it is another publisher's timeline."""
        if dec is None:
            return
        t_ns, est, nis, reset, t, epoch_ns = dec
        now = time.monotonic()
        why = reset_reason(t_ns, reset, epoch_ns, self.epoch_ns, self.last_stamp)
        if why and self.epoch_ns is not None and not follows(
                source, seq, self.source, self.last_seq, self.last_rx_steady, now):
            self.foreign += 1
            if self.foreign in (1, 10, 100) or self.foreign % 1000 == 0:
                self.get_logger().warning(foreign_text(why, epoch_ns, t_ns, self.foreign))
            return
        if why:
            if self.epoch_ns is not None:
                self._note_reset(why, t_ns)
            self.det.reset()
        self.source, self.last_seq, self.last_rx_steady = source, seq, now
        self.last_stamp, self.last_rx, self.epoch_ns = t_ns, self.get_clock().now(), epoch_ns
        self.n += 1
        out = self.det.step(t, est, nis)
        self.stale = False
        changed, offer, ts = False, self.throttle.offer, t_ns / 1e9
        for s in out:
            self.last[s.fault] = s
            changed |= offer(s.fault, s.level, ts, s.statistic, s.estimate, s.message)
        if changed or self._event:
            self._pending_diag = True
        self._publish(t_ns, out)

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
        """The statuses of one decision at stamp ``t_ns`` on ``status_topic`` (CDR bytes
        written in Python with raw_cdr); /diagnostics at once on a level change or a reset."""
        if self.p["raw_cdr"]:
            sec, nsec = divmod(t_ns, 1_000_000_000)
            self.pub.publish(encode_array(sec, nsec, [to_tuple(status_fields(self, s)) for s in out]))
        else:
            self.pub.publish(self._array([to_status(status_fields(self, s)) for s in out], ns_stamp(t_ns)))
        if self._pending_diag:
            self.publish_diagnostics()

    def publish_diagnostics(self, roll=False):
        """/diagnostics (diagnostic_updater style, node-clock stamp): the worst levels since
        the previous periodic publication; ``roll``: that publication, the windows start over."""
        self._pending_diag = False
        event, self._event = self._event, ""
        sts = diagnostics_statuses(self, event)
        if roll:
            self.throttle.roll()
        if sts:
            self.diag_pub.publish(self._array(sts))

    def _array(self, statuses, stamp=None):
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg() if stamp is None else stamp
        arr.status = statuses
        return arr

    def on_period(self):
        self.publish_diagnostics(roll=True)

    def _stale_text(self):
        return stale_text((self.get_clock().now() - self.last_rx).nanoseconds / 1e9, self.n)

    def _publish_stale(self, pub, text, stamp=None):
        pub.publish(self._array(stale_statuses(self, text), (stamp or self.get_clock().now()).to_msg()))

    def on_timer(self):
        now = self.get_clock().now()
        age = (now - self.last_rx).nanoseconds / 1e9
        if age < self.p["stale_timeout"]:
            return
        if self.stale and self.last_stale_pub is not None and \
                (now - self.last_stale_pub).nanoseconds / 1e9 < self.p["stale_period"]:
            return
        text = self._stale_text()
        # every fault a STALE sample (node clock), every stale_period while no estimate comes
        changed = offer_stale(self, now.nanoseconds / 1e9, text)
        if not self.stale:
            self.get_logger().warning(f"no estimate for {age:.2f} s: statuses STALE")
        if changed:
            self.publish_diagnostics()                         # a level change: at once
        self.stale = True
        self.last_stale_pub = now
        self._publish_stale(self.pub, text, now)


def _node_class():
    """The node class (kept for callers written before it was module-level)."""
    return Detector


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: Detector(argv))


if __name__ == "__main__":
    sys.exit(main())
