"""The ``fleet`` node: N actuators monitored from JointState streams in one process.

A thin adapter around :mod:`fdi_ros.fleet` (docs/FLEET.md). Parameters: ``actuators``
(names; default one actuator ``actuator`` on the shipped bags' joints), per actuator
``<name>.motor_joint`` / ``.servo_joint`` (the joints whose velocity is n_m and whose
position is s_m), ``<name>.joint_states_topic`` (default: the node's
``joint_states_topic``; one subscription per distinct topic, each topic a stream of its own:
its actuators' :class:`~fdi_ros.fleet.monitor.Fleet`, pairing, loss accounting, STALE and
per-sample status message), ``<name>.command.type`` (``joint_state``: ``.command.joint``'s velocity in
the JointState on ``command_topic``; ``array``: ``.command.index`` in the
``std_msgs/Float64MultiArray`` on ``command_array_topic``), ``<name>.hardware_id``,
``<name>.preset`` + ``<name>.estimator.*`` (estimator YAML keys) and
``<name>.detector_preset`` + ``<name>.detector.*`` (detector YAML keys), plus the node-level
keys of ``NODE_PARAMS``. Every measurement is parsed from its CDR bytes once
(``adapters.parse_joint_state``), paired with its command (``fdi_ros.pairing``), and steps
every actuator's filter and detector; per sample one ``DiagnosticArray`` on
``status_topic`` (``fdi/status``, stamped with the measurement, written as CDR bytes by
:class:`fdi_ros.fleet.status.FleetStatuses`) carries every actuator's fault statuses (and a
``filter`` status for an actuator whose sample was rejected, with the reason).
``/diagnostics`` gets every status the diagnostic_updater way
(:class:`fdi_ros.status_throttle.StatusThrottle`, as the detector node): each
``diagnostics_period`` of the node clock and at once on every level change, with the worst
level since the previous periodic publication, stamped with the node clock; STALE when no
measurement came for ``stale_timeout``. Status names ``"<node>: <actuator> <fault label>"``
and ``"<node>: <actuator> filter"``, ``hardware_id`` per actuator. The inputs are
subscribed by ``_common.input_subscription``, as the estimator's: their QoS is overridable
(``qos_overrides./<topic>.subscription.reliability:=best_effort`` for a SensorDataQoS
driver), and ``"<node>: input"`` turns WARN with the fix named while a publisher's QoS does
not match or no message came for ``input_timeout``. ``~/reset`` (``std_srvs/Trigger``,
behind ``allow_reset``) restarts every filter and detector at the next measurement; every
call is logged and shown on /diagnostics (``"<node>: reset"``). Every parameter is
read-only (the actuators are built once at start-up) and described.
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..fleet.monitor import (ERROR, TOPIC_DEFAULTS, Fleet, FleetConfigError, specs_from_params,
                             topic_groups)
from ..fleet.status import FleetStatuses
from ..fleet.stream import FleetStream
from ..status_throttle import StatusThrottle
from .adapters import parse_joint_state
from ._common import (StartupError, all_params, check_topic_name, descriptor, input_subscription,
                      reset_service, run_node, set_descriptor, status_prefix)
from .cdr import encode_array

PROG = "fleet"

#: node-level parameters: (default, description); all read at start-up only
NODE_PARAMS = {
    "joint_states_topic": (TOPIC_DEFAULTS["joint_states_topic"],
                           "sensor_msgs/JointState with every joint"),
    "command_topic": (TOPIC_DEFAULTS["command_topic"], "sensor_msgs/JointState speed commands "
                      "(velocity by joint name; actuators with command.type joint_state)"),
    "command_array_topic": (TOPIC_DEFAULTS["command_array_topic"], "std_msgs/Float64MultiArray "
                            "speed commands (actuators with command.type array, by index)"),
    "status_topic": ("fdi/status", "every sample's statuses of every actuator"),
    "diagnostics_topic": ("/diagnostics", "statuses at diagnostics_period and on level changes"),
    "diagnostics_period": (1.0, "seconds of the node clock between /diagnostics publications"),
    "stale_timeout": (1.0, "seconds without a measurement after which statuses are STALE"),
    "pairing_timeout": (0.1, "seconds of command silence after which the last command is held"),
    "time_jump_threshold": (0.5, "a stamp this far back (s) starts a new timeline"),
    "qos_depth": (1000, "queue depth of every subscription and publisher"),
    "publish_status": (True, "publish the per-sample status_topic"),
    "executor": ("lean", "lean (one rcl wait set) or single (rclpy's executor)"),
    "hardware_id": ("fleet", "hardware_id of the node's own input status (each actuator has its own)"),
}


def _check(p):
    for k in ("joint_states_topic", "command_topic", "command_array_topic", "status_topic",
              "diagnostics_topic"):
        if not isinstance(p[k], str) or not p[k]:
            raise StartupError(f"parameter '{k}': expected a non-empty topic name, got {p[k]!r}")
    for k in ("diagnostics_period", "stale_timeout", "pairing_timeout", "time_jump_threshold"):
        v = p[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise StartupError(f"parameter '{k}': expected a number > 0 (seconds), got {v!r}")
        p[k] = float(v)
    v = p["qos_depth"]
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise StartupError(f"parameter 'qos_depth': expected an integer >= 1, got {v!r}")
    if not isinstance(p["publish_status"], bool):
        raise StartupError(f"parameter 'publish_status': expected true or false, got {p['publish_status']!r}")
    if not isinstance(p["hardware_id"], str):
        raise StartupError(f"parameter 'hardware_id': expected a string, got {p['hardware_id']!r}")
    if p["executor"] not in ("lean", "single"):
        raise StartupError(f"parameter 'executor': expected lean or single, got {p['executor']!r}")


#: what an actuator setting ``<actuator>.<key>`` is (its descriptor's description)
ACTUATOR_TEXT = {
    "motor_joint": "joint whose velocity is the motor speed n_m",
    "servo_joint": "joint whose position is the servo position s_m",
    "command.type": "where n_ref comes from: joint_state (a velocity by joint name) or array "
                    "(an index in a Float64MultiArray)",
    "command.joint": "joint whose velocity in the command JointState is n_ref",
    "command.index": "index of n_ref in the Float64MultiArray",
    "joint_states_topic": "sensor_msgs/JointState topic of the actuator's joints (default: the "
                          "node's joint_states_topic; one subscription and stream per topic)",
    "hardware_id": "hardware_id of the actuator's statuses",
    "preset": "estimator parameter file (config/, e.g. ekf_nl)",
    "detector_preset": "detector parameter file (config/, e.g. detector_ekf_nl)",
}


def describe(node, params: dict) -> None:
    """Descriptors for the fleet's actuator parameters (declared from the overrides): a
    description and read-only (the actuators are built once at start-up), so ``ros2 param
    set`` refuses them instead of accepting a value that would not be used."""
    for name in params:
        head, _, rest = name.partition(".")
        if name == "actuators":
            text = "names of the monitored actuators"
        elif not rest:
            text = f"default {ACTUATOR_TEXT.get(name, name)} of every actuator"
        elif rest.startswith("estimator."):
            text = f"actuator {head}: estimator setting {rest[10:]} (docs/NODES.md, estimator)"
        elif rest.startswith("detector."):
            text = f"actuator {head}: detector setting {rest[9:]} (docs/NODES.md, detector)"
        else:
            text = f"actuator {head}: {ACTUATOR_TEXT.get(rest, rest)}"
        set_descriptor(node, name, descriptor(None, text + " (start-up only)", read_only=True))


class Stream:
    """One JointState topic's measurement stream: its actuators' :class:`Fleet`, their
    pairing (:class:`FleetStream`), throttle and statuses, and its STALE state."""

    def __init__(self, topic, specs, p, prefix):
        self.topic = topic
        self.fleet = Fleet(specs)
        self.stream = FleetStream(self.fleet, p["pairing_timeout"], p["time_jump_threshold"],
                                  p["qos_depth"])
        self.throttle = StatusThrottle(p["diagnostics_period"])
        self.statuses = FleetStatuses(prefix, self.fleet, self.throttle)
        # node clock of the latest measurement, read at most every _rx_every s (steady clock)
        self.last_rx, self.rx_mono = None, -math.inf
        self.stale = False
        self.sub = None


class FleetNode(Node):
    def __init__(self, argv=None):
        super().__init__("fleet", automatically_declare_parameters_from_overrides=True)
        p = {}
        for k, (default, desc) in NODE_PARAMS.items():
            d = ParameterDescriptor(description=desc, read_only=True, dynamic_typing=True)
            if not self.has_parameter(k):
                self.declare_parameter(k, default, d)
            else:                        # given as an override: declared already, describe it
                set_descriptor(self, k, d)
            p[k] = self.get_parameter(k).value
        _check(p)
        self.p = p
        try:
            given = all_params(self, exclude=NODE_PARAMS)
            describe(self, given)
            specs = specs_from_params(given)
            for sp in specs:
                check_topic_name(self, f"{sp.name}.joint_states_topic", sp.joint_states_topic)
            prefix = status_prefix(self)
            self.streams = [Stream(t, g, p, prefix) for t, g in topic_groups(specs, p["joint_states_topic"])]
        except FleetConfigError as e:
            raise StartupError(str(e)) from None
        # the first (with one topic: the only) stream, under the names of the one-topic node
        s0 = self.streams[0]
        self.fleet, self.stream, self.throttle, self.statuses = s0.fleet, s0.stream, s0.throttle, s0.statuses
        self._s0 = s0
        qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.status_pub = self.create_publisher(DiagnosticArray, p["status_topic"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], qos)

        def js(buf):
            m = parse_joint_state(buf)
            return m if m is not None else deserialize_message(bytes(buf), JointState)
        self._js = js
        self.cmd_sub = self.arr_sub = None
        self._js_cmd = [s for s in self.streams if s.fleet.commands.uses_joint_state]
        self._arr_cmd = [s for s in self.streams if s.fleet.commands.uses_array]
        # input_subscription: QoS overridable (qos_overrides./<topic>.subscription.*), an
        # incompatible publisher or silence for input_timeout makes "<node>: input" WARN
        if self._js_cmd:
            self.cmd_sub = input_subscription(self, JointState, p["command_topic"], self.on_command,
                                              qos, raw=True)
        if self._arr_cmd:
            self.arr_sub = input_subscription(self, Float64MultiArray, p["command_array_topic"],
                                              self.on_array, qos)
        # created after the command subscriptions: when a command and the measurement of
        # the same stamp are both waiting, the lean executor takes the command first, so the
        # filters step with their final command (no provisional step to correct)
        for k, st in enumerate(self.streams):
            cb = self.on_measurement if k == 0 else (lambda buf, st=st: self._measurement(st, buf))
            st.on_measurement = cb
            st.sub = input_subscription(self, JointState, st.topic, cb, qos, raw=True)
        self.meas_sub = s0.sub
        self._rx_every = min(0.01, p["stale_timeout"] / 10)
        self.n_samples = 0
        self._warned = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(p["pairing_timeout"] / 2, 0.05), self.on_pairing_timer, clock=steady)
        self.create_timer(min(p["diagnostics_period"], p["stale_timeout"]) / 4, self.on_diag_timer)
        reset_service(self, self.on_reset)
        self.executor_kind = p["executor"]
        self.get_logger().info("; ".join(
            f"{st.fleet.n} actuator(s) "
            + ", ".join(f"{s.name} (n_m {s.motor_joint}, s_m {s.servo_joint}, n_ref "
                        f"{s.command.describe()}, {s.preset})" for s in st.fleet.specs)
            + f" from {st.topic}" for st in self.streams))

    @property
    def stale(self) -> bool:
        return all(st.stale for st in self.streams)

    @property
    def last_rx(self):
        return self._s0.last_rx

    def _warn(self, key, text, period=2.0):
        now = time.monotonic()
        if now - self._warned.get(key, -1e9) >= period:
            if len(self._warned) > 200:
                self._warned.clear()
            self._warned[key] = now
            self.get_logger().warning(text)

    # ------------------------------------------------------------ input
    def on_measurement(self, buf):
        """A measurement of the first stream (the only one with one topic)."""
        st = self._s0
        now = time.monotonic()
        if now - st.rx_mono >= self._rx_every:   # the node clock's now() is costly
            st.last_rx, st.rx_mono = self.get_clock().now(), now
        self._handle(st.stream.measurement(self._js(buf), now), st)

    def _measurement(self, st, buf):
        now = time.monotonic()
        if now - st.rx_mono >= self._rx_every:
            st.last_rx, st.rx_mono = self.get_clock().now(), now
        self._handle(st.stream.measurement(self._js(buf), now), st)

    def on_command(self, buf):
        msg, now = self._js(buf), time.monotonic()
        for st in self._js_cmd:
            self._handle(st.stream.command(msg, now), st)

    def on_array(self, msg):
        for st in self._arr_cmd:
            st.stream.array(msg.data)

    def on_reset(self, request, response):
        """``~/reset`` (behind ``allow_reset``; logged and shown on /diagnostics by
        ``reset_service``): every filter and detector restarts at the next measurement."""
        for st in self.streams:
            st.stream.reset("service")
        n = sum(st.fleet.n for st in self.streams)
        response.success = True
        response.message = (f"every filter and detector of the {n} actuator(s) "
                            f"restarts at the next measurement")
        return response

    def on_pairing_timer(self):
        now = time.monotonic()
        for st in self.streams:
            self._handle(st.stream.tick(now), st)

    # ------------------------------------------------------------ output
    def _handle(self, samples, st):
        notes = st.stream.notes
        if notes:
            for key, text in notes:
                self._warn(key if len(self.streams) == 1 else f"{st.topic}:{key}",
                           text if len(self.streams) == 1 else f"{st.topic}: {text}")
            notes.clear()
        if not samples:
            return
        sample, pub = st.statuses.sample, self.p["publish_status"]
        specs = st.fleet.specs
        now_pub = []
        for t_ns, outcomes in samples:
            self.n_samples += 1
            buf, changed = sample(t_ns, outcomes, pub)
            if pub:
                self.status_pub.publish(buf)
            if changed:
                now_pub += changed
            for oc in outcomes:
                if oc.statuses is None and oc.level >= ERROR:
                    self._warn(f"rej{specs[oc.index].name}", f"{specs[oc.index].name}: {oc.problem}")
        st.stale = False
        if now_pub:
            self._publish_diag(dict.fromkeys(now_pub), st)

    def _publish_diag(self, keys, st):
        sts = st.statuses.diagnostics(keys)
        if sts:
            now = self.get_clock().now().nanoseconds
            sec, nsec = divmod(now, 1_000_000_000)
            self.diag_pub.publish(encode_array(sec, nsec, sts))

    def on_diag_timer(self):
        now = self.get_clock().now()
        ts = now.nanoseconds / 1e9
        many = len(self.streams) > 1
        for st in self.streams:
            if st.last_rx is None or (now - st.last_rx).nanoseconds / 1e9 >= self.p["stale_timeout"]:
                if not st.stale:
                    st.stale = True
                    text = ("no measurement received yet" if st.last_rx is None else
                            f"no measurement for {self.p['stale_timeout']:g} s")
                    if many:
                        text += f" on {st.sub.topic_name}"
                    if st.last_rx is not None:
                        self.get_logger().warning(f"{text}: statuses STALE")
                    changed = st.statuses.offer_stale(ts, text)
                    if changed:                    # a level change: at once
                        self._publish_diag(changed, st)
            if st.throttle.due(ts):
                self._publish_diag(st.throttle.keys(), st)
                st.throttle.roll()


def _node_class():
    """The node class (kept for callers of the earlier factory)."""
    return FleetNode


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: _node_class()(argv))


if __name__ == "__main__":
    sys.exit(main())
