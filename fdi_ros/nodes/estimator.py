"""The ``estimator`` node: the EKF parameter estimator (``ParameterEKF``) behind ROS topics.

A thin adapter around two ROS-free parts: the :class:`~fdi_ros.pairing.StreamPairer`, which
pairs each measurement with the command of the same or latest earlier stamp of its timeline
(the same code pairs a bag offline, so online equals offline by construction; design, window
and counters in docs/PAIRING.md), and ``ParameterEKF``, stepped as the pairer says: measurement
k as soon as the command of t_{k-1} is final, with a provisional command that the final one
replaces (``ParameterEKF.set_input``) before the next step. Parameters: ``estimator_params``
(the node's keys, and the estimator YAML of ``preset`` for the filter). It subscribes
``actuator/joint_states`` and ``actuator/speed_command`` (relative names; for a ``rotor``
preset ``rotor/displacements`` and ``rotor/shaft``, the message → y / command → u mapping by
model kind in ``adapters.py``) and publishes one ``fdi/estimate`` per accepted measurement,
stamped with it (encoding in ``_common``). Its status on ``/diagnostics``
(``estimator_status``): ERROR when the NIS divergence guard re-initialised the filter, WARN for
every measurement or command not used (counted by reason) and when no detector subscribes to
the estimates; published the diagnostic_updater way (:class:`~fdi_ros.status_throttle.
StatusThrottle`, as the detector): every ``diagnostics_period`` and at once on a level change,
with the worst level since the previous periodic publication. The input subscriptions are
``_common.input_subscription``'s (QoS overridable, ``"<node>: input"`` WARN on an incompatible
publisher or silence for ``input_timeout``). ``~/reset`` (std_srvs/Trigger) clears the filter
and all pairing state.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..pairing import DROP, FINAL, NOTE, RESET, STEP, StreamPairer
from ..status_throttle import StatusThrottle
from ._common import (apply_sched, input_subscription, key_values, level_bytes, reset_service,
                      run_node, stamp_ns, status_prefix, warn_unapplied_sections)
from .estimator_params import (DEFAULT_PRESET, NODE_PARAMS, PROG, build_config,  # noqa: F401
                               declare_params, pairing_config)
from .estimator_publish import problem, publish_estimate
from .estimator_status import PAIRER_PROBLEMS, filter_status, stats, status_pairs


class Estimator(Node):
    def __init__(self, argv=None):
        super().__init__("estimator", automatically_declare_parameters_from_overrides=True)
        warn_unapplied_sections(self, argv)
        p, core = declare_params(self)
        self.p = p
        self.config = build_config(core)
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger

        from ..estimation.ekf import ParameterEKF
        from .adapters import adapter_for
        self.ekf = ParameterEKF(self.config)
        self.adapter = adapter_for(self.config, self.ekf)   # its topic defaults unless given
        overrides = getattr(self, "_parameter_overrides", {})
        p.update({k: v for k, v in self.adapter.defaults.items() if k not in overrides})
        self.throttle = StatusThrottle(p["diagnostics_period"])
        self._subs = -1                         # estimate subscribers at the last check
        self._filter_now = -1                   # the filter status's level last offered
        self._init_state()
        qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.pub = self.create_publisher(DiagnosticArray, p["estimate_topic"], qos)
        self._est_topic = self.pub.topic_name
        self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], 10)
        parse = getattr(self.adapter, "parse", None)    # raw CDR parsed in Python
        if not p["raw_cdr"] and self.adapter.kind != "rotor":
            parse = None
        if parse is not None:
            from rclpy.serialization import deserialize_message
            self._conv = lambda b: parse(b) or deserialize_message(b, JointState)
        else:
            self._conv = lambda m: m
        self._taking = False
        # the composed pair's intra-process handoff (pair.py); None: over DDS only
        self.local, self.local_state, self.local_copies, self.n_handed = None, "off (standalone)", None, 0
        raw = parse is not None
        self.meas_sub = input_subscription(
            self, JointState, p["measurement_topic"], lambda m: self._on_msg(self.on_measurement, m), qos, raw=raw)
        self.cmd_sub = input_subscription(
            self, JointState, p["command_topic"], lambda m: self._on_msg(self.on_command, m), qos, raw=raw)
        reset_service(self, self.on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(p["pairing_timeout"] / 2, 0.05), self.on_pairing_timer, clock=steady)
        self.create_timer(p["diagnostics_period"], self.publish_status, clock=steady)
        # a detector (dis)appearing changes the level: seen within 0.1 s, published at once
        self.create_timer(min(p["diagnostics_period"], 0.1), self.check_subscribers, clock=steady)
        self.sched = apply_sched(p["sched_priority"], p["cpu_affinity"], self.get_logger())
        self.executor_kind = p["executor"]
        self.get_logger().info(
            f"preset {self.config.preset} (model {self.config.model}, estimating "
            f"{list(self.config.estimate)}); {p['measurement_topic']} + {p['command_topic']} "
            f"-> {p['estimate_topic']}")

    def _init_state(self):
        """A fresh pairer (from the current parameters) and fresh node counters."""
        self.pairer = StreamPairer(pairing_config(self.p, self.config), valid=self.adapter.valid)
        self.epoch_ns = None                    # filter time origin (the timeline's first stamp)
        self._stepped = False                   # the last STEP was accepted by the filter
        self.own = dict(processed=0, rejected=0, service_resets=0, guard_trips=0)
        self._reported = self.counts            # at the previous periodic publication
        self._sig = self._problem_sig()
        w = self.p["stats_window"]
        self.stamps, self.compute, self.nis = deque(maxlen=w), deque(maxlen=w), deque(maxlen=w)
        self.compute_max, self._warned, self._n_pub = 0.0, {}, 0

    @property
    def counts(self) -> dict:
        c = dict(self.pairer.counts)
        c.update(self.own, rejected=self.own["rejected"] + c["malformed"])
        return c

    def _problem_sig(self) -> tuple:
        """The counters whose increase raises the filter status (cheap: read per call)."""
        pc, own = self.pairer.counts, self.own
        return (own["rejected"], own["guard_trips"], *[pc[k] for k in PAIRER_PROBLEMS])

    @property
    def pending(self):
        return self.pairer.pending

    @property
    def last_problem(self) -> str:
        return self.pairer.last_problem

    def _warn(self, key, text, period=2.0):
        now = time.monotonic()
        if len(self._warned) > 200:
            self._warned.clear()
        if now - self._warned.get(key, -1e9) >= period:
            self._warned[key] = now
            self.get_logger().warning(text)

    # ------------------------------------------------------------ callbacks
    def _on_msg(self, cb, m):
        cb(self._conv(m))
        if self.p["take_all"] and not self._taking:
            self._taking = True
            try:   # the messages already queued on both subscriptions, in this wake
                for _ in range(2 * self.p["qos_depth"]):
                    if not (self._take(self.cmd_sub, self.on_command) | self._take(self.meas_sub, self.on_measurement)):
                        break
            finally:
                self._taking = False

    def _take(self, sub, cb) -> bool:
        try:
            with sub.handle:
                info = sub.handle.take_message(sub.msg_type, sub.raw)
        except Exception:  # rclpy internals changed: one message per wake
            return False
        if info is not None:
            cb(self._conv(info[0]))
        return info is not None

    def on_measurement(self, msg):
        y = self.adapter.measurement(msg)
        ok = all(math.isfinite(v) for v in y)
        item = (msg.header.stamp, y, None if ok else problem(self.adapter, msg))
        self._apply(self.pairer.measurement(stamp_ns(msg.header.stamp), item, ok, time.monotonic()))

    def on_command(self, msg):
        self._apply(self.pairer.command(stamp_ns(msg.header.stamp), self.adapter.command(msg),
                                        time.monotonic()))

    def on_pairing_timer(self):
        if self.pairer.pending or self.pairer.open is not None or self.pairer.m_cand:
            # commands queued in the middleware first: a CPU-starved executor runs this timer
            # late, and its callback times then say nothing about the stream
            for _ in range(self.p["qos_depth"]):
                if not self._take(self.cmd_sub, self.on_command):
                    break
            self._apply(self.pairer.tick(time.monotonic()))

    def on_reset(self, request, response):
        self.own["service_resets"] += 1
        self.pairer.reset("service")
        self.ekf.reset()
        self.epoch_ns, self._stepped = None, False
        self.get_logger().info("filter and pairing reset by service call")
        response.success = True
        response.message = "filter and pairing state reset; it restarts at the next measurement"
        return response

    # ------------------------------------------------------------ the pairer's decisions
    def _apply(self, events):
        from ..estimation.ekf import RejectedSample
        if not events:
            return
        for ev in events:
            kind = ev[0]
            if kind == STEP:
                self._stepped = self._process(ev[1], ev[2], ev[3])
            elif kind == FINAL:
                if ev[3] and self._stepped:
                    try:
                        self.ekf.set_input(self.adapter.u_vector(ev[2], ev[1]))
                    except RejectedSample as e:
                        self._warn("setinput", f"the command for the measurement at {ev[1] / 1e9:.6f} s "
                                               f"is not usable ({e}): the provisional one is kept")
            elif kind == RESET:
                self.ekf.reset()
                self.epoch_ns, self._stepped = ev[1], False
            elif kind == DROP:
                text = ev[4] if ev[3] != "malformed" else f"{ev[4]}: {ev[2][2]}"
                self._warn(ev[3], text)
            elif kind == NOTE:
                self._warn(ev[1], ev[2], period=0.0 if ev[1] == "jump" else 2.0)
        sig = self._problem_sig()
        if sig != self._sig:             # a problem counter rose: the level may have risen
            self._sig = sig
            self._offer_filter(rises_only=True)

    def _process(self, t_ns, item, u) -> bool:
        """Step the filter with the measurement and the command u; publish. True when the
        step was accepted (the filter holds the command it stored)."""
        from ..estimation.ekf import RejectedSample
        stamp, y, why = item
        t0 = time.perf_counter()
        try:
            r = self.ekf.step((t_ns - self.epoch_ns) / 1e9, y, self.adapter.u_vector(u, t_ns))
        except RejectedSample as e:
            self.own["rejected"] += 1
            self.pairer.last_problem = f"rejected the measurement at {t_ns / 1e9:.6f} s: {why or e}"
            self._warn("rej:" + (why or str(e)), self.pairer.last_problem)
            return False
        dt = time.perf_counter() - t0
        self.compute.append(dt)
        self.compute_max = max(self.compute_max, dt)
        self.stamps.append(t_ns)
        self.nis.append(r.nis)
        self.own["processed"] += 1
        if r.guard_tripped:
            self.own["guard_trips"] += 1
            self.pairer.last_problem = (f"NIS divergence guard tripped at {t_ns / 1e9:.6f} s "
                                        f"({self._guard()}): filter re-initialised")
            self._warn("guard", self.pairer.last_problem)
        self._n_pub = 1 if r.reset else self._n_pub + 1
        if (self._n_pub - 1) % self.p["publish_every"] == 0:   # the first, then every k-th
            publish_estimate(self, stamp, r)
        return True

    def _guard(self) -> str:
        return f"mean NIS over {self.config.guard_window} samples > {self.config.guard_nis:g}"

    # ------------------------------------------------------------ diagnostics
    def _filter_level(self, c=None, new=None):
        """(level, message) of the filter status: the problems since the previous periodic
        publication (``new``; default: counted now) and the estimate subscribers."""
        if c is None:
            c = self.counts
        if new is None:
            new = {k: c[k] - self._reported.get(k, 0) for k in c}
        rate, nis_mean, _ = stats(self.stamps, self.nis, self.compute)
        return filter_status(c, new, guard=self._guard(), subscribers=max(self._subs, 0),
                             local=self.local is not None, rate=rate, nis_mean=nis_mean,
                             estimate_topic=self._est_topic)

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds / 1e9

    def _offer_filter(self, rises_only=False) -> None:
        """Offer the filter status's level now to the throttle; publish at once when it
        changed (``rises_only``: only when it rose, the per-sample check: a problem counted
        since the previous periodic publication keeps its level until the next one)."""
        if self._subs < 0:
            self._subs = self.pub.get_subscription_count()
        level, msg = self._filter_level()
        if rises_only and level <= self._filter_now:
            return
        self._filter_now = level
        if self.throttle.offer("filter", level, self._now_s(), message=msg):
            self._publish_filter()

    def check_subscribers(self) -> None:
        """A detector subscribing or going away changes the filter status's level: at once."""
        subs = self.pub.get_subscription_count()
        if (subs == 0) != (self._subs == 0) or self._subs < 0:
            self._subs = subs
            self._offer_filter()
        self._subs = subs

    def publish_status(self):
        """The periodic publication: the worst level since the previous one (rises were
        published at once), then a new window with the level in force (no problem counted
        yet; a missing detector is still one)."""
        c = self.counts
        if self._subs < 0:
            self._subs = self.pub.get_subscription_count()
        t = self._now_s()
        level, msg = self._filter_level(c)
        self.throttle.offer("filter", level, t, message=msg)
        self._publish_filter(c)
        self._reported = c
        self._sig = self._problem_sig()
        level, msg = self._filter_level(c, {k: 0 for k in c})
        self.throttle.offer("filter", level, t, message=msg)
        self._filter_now = level
        self.throttle.roll()

    def _publish_filter(self, c=None):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        if c is None:
            c = self.counts
        rate, nis_mean, comp = stats(self.stamps, self.nis, self.compute)
        level, msg, episode = self.throttle.report("filter")
        pairs = status_pairs(self, c, rate, nis_mean, comp, max(self._subs, 0))
        pairs += [kv for kv in episode if kv[0] in ("level_now", "worst_onset", "worst_end")]
        st = DiagnosticStatus(level=level_bytes(level), name=f"{status_prefix(self)}: filter",
                              hardware_id=self.p["hardware_id"], message=msg, values=key_values(pairs))
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


def _node_class():
    """The node class (kept for callers written before it was module-level)."""
    return Estimator


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: Estimator(argv))


if __name__ == "__main__":
    sys.exit(main())
