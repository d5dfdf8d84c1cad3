"""Message adapters of the estimator node: message → measurement vector y, command → input u.

The estimator node pairs two ``sensor_msgs/JointState`` streams (measurements and known
inputs) and feeds ``ParameterEKF.step(t, y, u)``. What the messages mean depends on the
system the preset models; the adapter is chosen by the preset's model kind
(:func:`adapter_for`):

- :class:`ActuatorAdapter` (models ``soft``, ``linear``, …): ``actuator/joint_states``
  → ``y = [n_m, s_m/α]`` (``velocity[motor]``, ``position[servo]``), ``actuator/speed_command``
  → ``u = [n_ref]`` (``velocity[motor]``); ``hardware_id`` ``industrial_actuator``. This is
  exactly what the node did before the adapters existed (``bagio.actuator_bag``).
- :class:`RotorAdapter` (model ``rotor``): ``rotor/displacements`` → ``y`` = ``position`` of
  the model's measured DOFs, taken **by name** (``[n3_y, n3_z, n9_y, n9_z]`` for the shipped
  preset; a missing name or a wrongly sized message gives NaN, which the node rejects);
  ``rotor/shaft`` → ``u = Ω²[cos Ωt, sin Ωt]`` from ``position[0]`` = shaft angle and
  ``velocity[0]`` = Ω (:func:`fdi_ros.bagio.rotor_bag.shaft_input`, the same function the
  offline reader uses, so the node reproduces ``read_rotor_bag`` bit for bit), the angle
  advanced by Ω·(t_meas − t_shaft) when the paired shaft message is older than the
  measurement (a lost or late key-phasor message);
  ``hardware_id`` ``rotor``. The rotor's messages are parsed from raw CDR
(:func:`parse_joint_state`, ``RotorAdapter.parse``) when the node subscribes raw; the
actuator's too (``ActuatorAdapter.parse``) when the estimator's ``raw_cdr`` is true.

``command()`` returns the value stored in the node's command timeline; ``valid()`` says
whether it is usable (a malformed one is replaced by the last valid one, as offline) and
``u_vector()`` turns it into the EKF input. The topic and hardware_id defaults apply only
when the node's parameters do not set them. ROS-free (duck-typed on the message fields).
"""
from __future__ import annotations

import math
import struct

import numpy as np


class ActuatorAdapter:
    kind = "actuator"
    defaults = {"measurement_topic": "actuator/joint_states",
                "command_topic": "actuator/speed_command",
                "hardware_id": "industrial_actuator"}

    def __init__(self, ekf):
        # the actuator's second output is the position divided by the sensor scale α
        self.alpha = float(getattr(getattr(ekf.model, "params", None), "alpha", 1.0))

    def measurement(self, msg):
        from ..bagio.actuator_bag import _measurement

        n_m, s_m = _measurement(msg)
        return (n_m, s_m / self.alpha)

    def command(self, msg):
        from ..bagio.actuator_bag import _command

        return _command(msg)

    @staticmethod
    def valid(u) -> bool:
        return math.isfinite(u)

    @staticmethod
    def u_vector(u, t_ns=None):
        return [u]   # the speed command is held until the next one (ZOH), as offline


class _Stamp:
    __slots__ = ("sec", "nanosec")

    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


class _Header:
    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp, frame_id):
        self.stamp, self.frame_id = stamp, frame_id


class RawJointState:
    """The fields of a ``sensor_msgs/JointState`` parsed from its CDR bytes (duck-typed for the
    adapters and the estimator node: ``header.stamp.sec/nanosec``, ``name``, ``position``,
    ``velocity``, ``effort``). ``header.stamp`` is converted to a ROS ``Time`` only when a
    message is built from it (``ros_stamp``)."""

    __slots__ = ("header", "name", "position", "velocity", "effort")

    def __init__(self, header, name, position, velocity, effort):
        self.header, self.name = header, name
        self.position, self.velocity, self.effort = position, velocity, effort


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def parse_joint_state(buf) -> RawJointState | None:
    """Parse a little-endian CDR ``sensor_msgs/JointState`` (rosbag2/rclpy serialisation:
    4-byte encapsulation header, then alignment relative to the payload); ``None`` if the
    bytes do not parse (the caller falls back to rclpy's deserialiser)."""
    b = memoryview(buf)
    try:
        if len(b) < 16 or b[1] != 1:              # CDR_LE / PL_CDR_LE only
            return None
        o = 4
        sec, nsec = _STAMP.unpack_from(b, o)
        o += 8
        n, = _U32.unpack_from(b, o)
        o += 4
        frame = bytes(b[o:o + n - 1]).decode() if n else ""
        o += n
        o += (-(o - 4)) % 4
        count, = _U32.unpack_from(b, o)
        o += 4
        names = []
        for _ in range(count):
            o += (-(o - 4)) % 4
            n, = _U32.unpack_from(b, o)
            o += 4
            names.append(bytes(b[o:o + n - 1]).decode())
            o += n
        arrays = []
        for _ in range(3):
            o += (-(o - 4)) % 4
            count, = _U32.unpack_from(b, o)
            o += 4
            if count:
                o += (-(o - 4)) % 8
                arrays.append(struct.unpack_from(f"<{count}d", b, o))
                o += 8 * count
            else:
                arrays.append(())
        if o > len(b):
            return None
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return RawJointState(_Header(_Stamp(sec, nsec), frame), names, *arrays)


def ros_stamp(stamp):
    """A ``builtin_interfaces/Time`` for a parsed or a real stamp."""
    if type(stamp) is _Stamp:
        from builtin_interfaces.msg import Time
        return Time(sec=stamp.sec, nanosec=stamp.nanosec)
    return stamp


class RotorAdapter:
    kind = "rotor"
    defaults = {"measurement_topic": "rotor/displacements",
                "command_topic": "rotor/shaft",
                "hardware_id": "rotor",
                "publish_states": False,
                "publish_every": 4,          # = evaluation.rotor_detect.PUBLISH_EVERY
                "take_all": True,
                "raw_cdr": True,             # fdi/estimate as CDR bytes (nodes.cdr)
                "qos_depth": 10000}          # 2.5 s of 2 kHz rotor messages: a CPU stall is
                                             # absorbed instead of overflowing the queue

    def __init__(self, ekf):
        self.names = tuple(ekf.model.output_names)
        self._index = {}          # msg.name tuple -> indices of the measured DOFs (or None)

    #: the node subscribes raw CDR and parses it here (at 2 kHz rclpy's deserialiser is a
    #: large share of the node's CPU); None from the parser -> rclpy's deserialiser
    parse = staticmethod(parse_joint_state)

    def measurement(self, msg):
        names = tuple(msg.name)
        idx = self._index.get(names, False)
        if idx is False:
            try:
                idx = [names.index(n) for n in self.names]
            except ValueError:
                idx = None
            if len(self._index) < 16:
                self._index[names] = idx
        pos = msg.position
        if idx is None or len(pos) != len(names):
            return (math.nan,) * len(self.names)
        return tuple(float(pos[i]) for i in idx)

    def command(self, msg):
        if len(msg.position) < 1 or len(msg.velocity) < 1:
            return (math.nan, math.nan, 0)
        st = msg.header.stamp
        return (float(msg.position[0]), float(msg.velocity[0]),
                int(st.sec) * 1_000_000_000 + int(st.nanosec))

    @staticmethod
    def valid(u) -> bool:
        return math.isfinite(u[0]) and math.isfinite(u[1])

    @staticmethod
    def u_vector(u, t_ns=None):
        """u at the measurement stamp: the key-phasor angle advanced by Ω·(t − t_shaft).
        A held shaft message (lost or late) must not lag the rotating force by Ω·Δt (3° per
        missing 2 kHz sample); with the shaft stamped as the measurement (the bags) the
        advance is exactly 0 and u equals ``read_rotor_bag``'s."""
        from ..bagio.rotor_bag import shaft_input

        angle, omega, st = u
        if t_ns is not None and t_ns != st:
            angle = angle + omega * ((t_ns - st) / 1e9)
        return shaft_input(angle, omega)


#: the actuator's JointStates parsed from raw CDR as the rotor's (cheaper than rclpy's
#: deserialiser); the estimator subscribes raw when its ``raw_cdr`` is true
ActuatorAdapter.parse = staticmethod(parse_joint_state)


def adapter_for(config, ekf):
    """The adapter for an :class:`~fdi_ros.estimation.config.EKFConfig`'s model kind."""
    return RotorAdapter(ekf) if config.model == "rotor" else ActuatorAdapter(ekf)
