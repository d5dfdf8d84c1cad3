"""The ``fleet`` node: N actuators monitored from one JointState stream in one process.

A thin adapter around :mod:`fdi_ros.fleet` (docs/FLEET.md). Parameters: ``actuators``
(names; default one actuator ``actuator`` on the shipped bags' joints), per actuator
``<name>.motor_joint`` / ``.servo_joint`` (the joints whose velocity is n_m and whose
position is s_m), ``<name>.command.type`` (``joint_state``: ``.command.joint``'s velocity in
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

from ..fleet.monitor import ERROR, Fleet, FleetConfigError, specs_from_params
from ..fleet.status import FleetStatuses
from ..fleet.stream import FleetStream
from ..status_throttle import StatusThrottle
from .adapters import parse_joint_state
from ._common import (StartupError, all_params, descriptor, input_subscription, reset_service,
                      run_node, set_descriptor, status_prefix)
from .cdr import encode_array

PROG = "fleet"

#: node-level parameters: (default, description); all read at start-up only
NODE_PARAMS = {
    "joint_states_topic": ("actuator/joint_states", "sensor_msgs/JointState with every joint"),
    "command_topic": ("actuator/speed_command", "sensor_msgs/JointState speed commands "
                      "(velocity by joint name; actuators with command.type joint_state)"),
    "command_array_topic": ("commands", "std_msgs/Float64MultiArray speed commands "
                            "(actuators with command.type array, by index)"),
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
            self.fleet = Fleet(specs)
        except FleetConfigError as e:
            raise StartupError(str(e)) from None
        self.stream = FleetStream(self.fleet, p["pairing_timeout"], p["time_jump_threshold"],
                                  p["qos_depth"])
        self.throttle = StatusThrottle(p["diagnostics_period"])
        self.statuses = FleetStatuses(status_prefix(self), self.fleet, self.throttle)
        qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.status_pub = self.create_publisher(DiagnosticArray, p["status_topic"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], qos)

        def js(buf):
            m = parse_joint_state(buf)
            return m if m is not None else deserialize_message(bytes(buf), JointState)
        self._js = js
        cs = self.fleet.commands
        self.cmd_sub = self.arr_sub = None
        # input_subscription: QoS overridable (qos_overrides./<topic>.subscription.*), an
        # incompatible publisher or silence for input_timeout makes "<node>: input" WARN
        if cs.uses_joint_state:
            self.cmd_sub = input_subscription(self, JointState, p["command_topic"], self.on_command,
                                              qos, raw=True)
        if cs.uses_array:
            self.arr_sub = input_subscription(self, Float64MultiArray, p["command_array_topic"],
                                              self.on_array, qos)
        # created after the command subscriptions: when a command and the measurement of
        # the same stamp are both waiting, the lean executor takes the command first, so the
        # filters step with their final command (no provisional step to correct)
        self.meas_sub = input_subscription(self, JointState, p["joint_states_topic"],
                                           self.on_measurement, qos, raw=True)
        # node clock of the latest measurement, read at most every _rx_every s (steady clock)
        self.last_rx, self._rx_mono = None, -math.inf
        self._rx_every = min(0.01, p["stale_timeout"] / 10)
        self.stale = False
        self.n_samples = 0
        self._warned = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(p["pairing_timeout"] / 2, 0.05), self.on_pairing_timer, clock=steady)
        self.create_timer(min(p["diagnostics_period"], p["stale_timeout"]) / 4, self.on_diag_timer)
        reset_service(self, self.on_reset)
        self.executor_kind = p["executor"]
        self.get_logger().info(
            f"{self.fleet.n} actuator(s) "
            + ", ".join(f"{s.name} (n_m {s.motor_joint}, s_m {s.servo_joint}, n_ref "
                        f"{s.command.describe()}, {s.preset})" for s in specs)
            + f" from {p['joint_states_topic']}")

    def _warn(self, key, text, period=2.0):
        now = time.monotonic()
        if now - self._warned.get(key, -1e9) >= period:
            if len(self._warned) > 200:
                self._warned.clear()
            self._warned[key] = now
            self.get_logger().warning(text)

    # ------------------------------------------------------------ input
    def on_measurement(self, buf):
        now = time.monotonic()
        if now - self._rx_mono >= self._rx_every:   # the node clock's now() is costly
            self.last_rx, self._rx_mono = self.get_clock().now(), now
        self._handle(self.stream.measurement(self._js(buf), now))

    def on_command(self, buf):
        self._handle(self.stream.command(self._js(buf), time.monotonic()))

    def on_array(self, msg):
        self.stream.array(msg.data)

    def on_reset(self, request, response):
        """``~/reset`` (behind ``allow_reset``; logged and shown on /diagnostics by
        ``reset_service``): every filter and detector restarts at the next measurement."""
        self.stream.reset("service")
        response.success = True
        response.message = (f"every filter and detector of the {self.fleet.n} actuator(s) "
                            f"restarts at the next measurement")
        return response

    def on_pairing_timer(self):
        self._handle(self.stream.tick(time.monotonic()))

    # ------------------------------------------------------------ output
    def _handle(self, samples):
        notes = self.stream.notes
        if notes:
            for key, text in notes:
                self._warn(key, text)
            notes.clear()
        if not samples:
            return
        sample, pub = self.statuses.sample, self.p["publish_status"]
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
                    self._warn(f"rej{oc.index}", f"{self.fleet.specs[oc.index].name}: {oc.problem}")
        self.stale = False
        if now_pub:
            self._publish_diag(dict.fromkeys(now_pub))

    def _publish_diag(self, keys):
        sts = self.statuses.diagnostics(keys)
        if sts:
            now = self.get_clock().now().nanoseconds
            sec, nsec = divmod(now, 1_000_000_000)
            self.diag_pub.publish(encode_array(sec, nsec, sts))

    def on_diag_timer(self):
        now = self.get_clock().now()
        ts = now.nanoseconds / 1e9
        if self.last_rx is None or (now - self.last_rx).nanoseconds / 1e9 >= self.p["stale_timeout"]:
            if not self.stale:
                self.stale = True
                text = ("no measurement received yet" if self.last_rx is None else
                        f"no measurement for {self.p['stale_timeout']:g} s")
                if self.last_rx is not None:
                    self.get_logger().warning(f"{text}: statuses STALE")
                changed = self.statuses.offer_stale(ts, text)
                if changed:                    # a level change: at once
                    self._publish_diag(changed)
        if self.throttle.due(ts):
            self._publish_diag(self.throttle.keys())
            self.throttle.roll()


def _node_class():
    """The node class (kept for callers of the earlier factory)."""
    return FleetNode


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: _node_class()(argv))


if __name__ == "__main__":
    sys.exit(main())
