"""A robot's topics mapped onto one actuator's n_m, s_m and n_ref, for recordings off a robot.

A robot's bag does not follow the bag interface (``/actuator/joint_states`` with joints
``motor``/``servo``): it has one ``sensor_msgs/JointState`` with every joint, names in any
order, and speed commands either as a JointState (velocity by joint name) or as a
``std_msgs/Float64MultiArray`` (by index, ros2_control's forward command controllers).
The fleet node already maps such streams (docs/FLEET.md); this module reads a bag the same
way, with the fleet's own code, so that identification and calibration see exactly what the
monitor will see:

- :func:`topic_map` takes the fleet node's parameters — its parameter file (``--params-file``,
  the section ``fleet`` or ``/**``) and/or the same parameters given one by one — and checks
  the actuator's settings with :func:`fdi_ros.fleet.monitor.specs_from_params` (its errors
  name the parameter). The node-level topic names default as in the fleet node.
  :func:`add_topic_args` / :func:`topics_from_args` are the same parameters as command-line
  options of ``fdi identify`` and ``fdi calibrate``.
- :func:`read_mapped_bag` reads n_m (``motor_joint``'s velocity) and s_m (``servo_joint``'s
  position) with :class:`fdi_ros.fleet.jointmap.JointMap`, the command with
  :class:`fdi_ros.fleet.commands.CommandSet`, and pairs them with the bag interface's own
  pairing (:func:`fdi_ros.bagio.actuator_bag.pair_bag_stream`): a JointState command by
  stamp (same or latest earlier), a Float64MultiArray — which has no stamp — as the fleet
  node takes it, the latest array logged before the measurement. It returns the same
  :class:`~fdi_ros.bagio.actuator_bag.ActuatorData` as the bag-interface reader.

ROS-free.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bagio.actuator_bag import JS_TYPE, JOINT_STATES, ActuatorData, BagError, open_bag, pair_bag_stream
from ..fleet.commands import ArrayCommand, CommandSet
from ..fleet.jointmap import JointMap
from ..fleet.monitor import (ACTUATOR_KEYS, DEFAULT_ACTUATOR, TOPIC_DEFAULTS, FleetConfigError,
                             specs_from_params)

ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
#: the fleet node's defaults of its topic parameters
NODE_TOPICS = TOPIC_DEFAULTS
#: the actuator settings that say where its data are (the others configure its monitor)
MAPPING_KEYS = ("motor_joint", "servo_joint", "command")


class TopicMapError(ValueError):
    """The topic mapping's parameters are wrong; the message names the parameter."""


@dataclass(frozen=True)
class TopicMap:
    """Where one actuator's data are in a robot's bag."""

    actuator: str
    joint_states_topic: str
    command_topic: str
    command_array_topic: str
    motor_joint: str
    servo_joint: str
    command: object                  # fleet.commands.JointStateCommand | ArrayCommand

    @property
    def uses_array(self) -> bool:
        return isinstance(self.command, ArrayCommand)

    def describe(self) -> str:
        src = (f"data[{self.command.index}] of {self.command_array_topic}" if self.uses_array
               else f"velocity[{self.command.joint}] of {self.command_topic}")
        return (f"actuator {self.actuator!r}: n_m velocity[{self.motor_joint}], s_m "
                f"position[{self.servo_joint}] of {self.joint_states_topic}; n_ref {src}")


def _topic(name, key: str) -> str:
    """A bag's topic name: a relative name is resolved in the root namespace."""
    if not isinstance(name, str) or not name or name.startswith("~"):
        raise TopicMapError(f"parameter '{key}': expected a topic name (absolute, or relative to "
                            f"the root namespace), got {name!r}")
    return name if name.startswith("/") else "/" + name


def topic_map(params_file=None, actuator: str | None = None, **given) -> TopicMap:
    """The mapping of one actuator from the fleet node's parameter file and/or parameters
    given one by one (``given``: the node's names — ``joint_states_topic``,
    ``command_topic``, ``command_array_topic``, ``motor_joint``, ``servo_joint``,
    ``command.type``, ``command.joint``, ``command.index`` — None meaning not given; they
    override the file). ``actuator`` picks one of the file's ``actuators`` (needed when it
    lists several)."""
    from ..paramfile import ParamFileError, load_params

    flat: dict = {}
    if params_file is not None:
        try:
            flat = load_params(params_file, "fleet")
        except (ParamFileError, FileNotFoundError) as e:
            raise TopicMapError(f"--params-file: {e}") from None
    names = flat.get("actuators", [DEFAULT_ACTUATOR])
    if isinstance(names, str) or not isinstance(names, (list, tuple)) or not names:
        raise TopicMapError(f"parameter 'actuators': expected a non-empty list of actuator names, "
                            f"got {names!r}")
    if actuator is None:
        if len(names) > 1:
            raise TopicMapError(f"--actuator: the parameter file lists actuators {list(names)}; "
                                f"say which one these recordings identify")
        actuator = names[0]
    elif actuator not in names:
        if params_file is not None and "actuators" in flat:
            raise TopicMapError(f"--actuator: {actuator!r} is not in the parameter file's actuators "
                                f"{list(names)}")
    given = {k: v for k, v in given.items() if v is not None}
    if "command.joint" in given and "command.index" in given:
        raise TopicMapError("--command-joint and --command-index: give one (a JointState command "
                            "by joint name, or a Float64MultiArray command by index)")
    # the actuator's own settings, checked by the fleet's parser; its monitor settings
    # (preset, estimator, detector, hardware_id) are not needed to read data and may name
    # a file that does not exist yet (the estimator being identified)
    monitor_keys = tuple(k for k in ACTUATOR_KEYS if k not in MAPPING_KEYS)
    sec = {k: v for k, v in flat.items()
           if k.startswith(actuator + ".") and k.split(".")[1] not in monitor_keys}
    if "command.index" in given:
        sec = {k: v for k, v in sec.items() if not k.startswith(f"{actuator}.command.")}
        sec[f"{actuator}.command.type"] = "array"
    if "command.joint" in given:
        sec = {k: v for k, v in sec.items() if not k.startswith(f"{actuator}.command.")}
        sec[f"{actuator}.command.type"] = "joint_state"
    for k in ("motor_joint", "servo_joint", "command.type", "command.joint", "command.index"):
        if k in given:
            sec[f"{actuator}.{k}"] = given[k]
    try:
        (spec,) = specs_from_params({"actuators": [actuator], **sec})
    except FleetConfigError as e:
        raise TopicMapError(str(e)) from None
    topics = {k: _topic(given.get(k, flat.get(k, NODE_TOPICS[k])), k) for k in NODE_TOPICS}
    cmd_key = "command_array_topic" if isinstance(spec.command, ArrayCommand) else "command_topic"
    if topics[cmd_key] == topics["joint_states_topic"]:
        raise TopicMapError(f"parameter '{cmd_key}': {topics[cmd_key]} is also the joint_states_topic; "
                            f"the speed command needs its own topic")
    return TopicMap(actuator, topics["joint_states_topic"], topics["command_topic"],
                    topics["command_array_topic"], spec.motor_joint, spec.servo_joint, spec.command)


@dataclass
class MappedData(ActuatorData):
    """:class:`ActuatorData` read through a :class:`TopicMap`; ``problem``: why the first
    unusable measurement was unusable (None: all were usable), ``unusable`` how many were."""

    problem: str | None = None
    unusable: int = 0


def _stamp_ns(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def read_mapped_bag(path, tmap: TopicMap) -> MappedData:
    """One actuator's measurements and commands from a robot's bag (module docstring);
    :class:`BagError` with the reason for a missing topic, a topic of the wrong type, or no
    usable measurement."""
    reader = open_bag(path)
    jst = tmap.joint_states_topic
    cmd = tmap.command_array_topic if tmap.uses_array else tmap.command_topic
    cmd_type = ARRAY_TYPE if tmap.uses_array else JS_TYPE
    jmap = JointMap([("velocity", tmap.motor_joint), ("position", tmap.servo_joint)])
    cmds = CommandSet([tmap.command])
    stream, meas = [], []
    problem, unusable = None, 0
    try:
        conns = {c.topic: c for c in reader.connections}
        for topic, typ in ((jst, JS_TYPE), (cmd, cmd_type)):
            c = conns.get(topic)
            if c is None:
                raise BagError(f"bag {path} has no {topic} topic (topics: {sorted(conns)}); "
                               f"{tmap.describe()}")
            if c.msgtype != typ:
                raise BagError(f"bag {path}: {topic} has type {c.msgtype}, expected {typ}")
        try:
            for conn, _t, raw in reader.messages(connections=[conns[jst], conns[cmd]]):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == jst:
                    t_ns = _stamp_ns(msg)
                    v, why = jmap.extract(msg)
                    bad = next((w for w in why if w is not None), None)
                    if bad is not None:
                        unusable += 1
                        problem = problem or bad
                    if tmap.uses_array:        # the array in force when the measurement came
                        stream.append(("c", t_ns, float(cmds.snapshot()[0][0])))
                    y = (float(v[0]), float(v[1]))
                    meas.append((t_ns, y))
                    stream.append(("m", t_ns, y))
                elif tmap.uses_array:
                    cmds.on_array(msg.data)
                else:
                    u, _why = cmds.from_joint_state(msg)
                    stream.append(("c", _stamp_ns(msg), float(u[0])))
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"bag {path} is corrupt or truncated: {e}") from None
    finally:
        reader.close()
    if not meas:
        raise BagError(f"bag {path}: {jst} has no messages")
    if unusable == len(meas):
        raise BagError(f"bag {path}: no usable measurement on {jst}: {problem}")
    try:
        t_ns, Y, n_ref = pair_bag_stream(path, stream, meas)
    except BagError as e:
        raise BagError(str(e).replace(JOINT_STATES, jst)) from None
    t0 = int(t_ns[0])
    return MappedData(path=str(path), t=(t_ns - t0) / 1e9, t0_ns=t0, n_m=Y[:, 0], s_m=Y[:, 1],
                      n_ref=n_ref, flagged=~np.all(np.isfinite(Y), axis=1), problem=problem,
                      unusable=unusable)


def first_command(d) -> int:
    """Index of the first sample with a finite command (a robot's recording may start before
    the first command arrived); len(t) when there is none."""
    ok = np.isfinite(np.asarray(d.n_ref, float))
    return int(np.argmax(ok)) if ok.any() else len(ok)


def add_topic_args(ap) -> None:
    """Options that map a robot's topics onto the actuator: the fleet node's parameter file
    and/or its parameters one by one (same names, ``_`` → ``-``); they override the file."""
    g = ap.add_argument_group(
        "recordings off a robot (the fleet node's mapping, docs/FLEET.md; default: the bag "
        "interface /actuator/joint_states + /actuator/speed_command)")
    g.add_argument("--params-file", help="the fleet node's parameter file (section fleet or /**)")
    g.add_argument("--actuator", help="which of its actuators (needed when it lists several)")
    g.add_argument("--joint-states-topic", help="sensor_msgs/JointState with every joint")
    g.add_argument("--motor-joint", help="joint whose velocity is the motor speed n_m")
    g.add_argument("--servo-joint", help="joint whose position is the servo position s_m")
    g.add_argument("--command-topic", help="sensor_msgs/JointState speed commands")
    g.add_argument("--command-joint", help="joint whose velocity on --command-topic is n_ref "
                                           "(default: --motor-joint)")
    g.add_argument("--command-array-topic", help="std_msgs/Float64MultiArray speed commands")
    g.add_argument("--command-index", type=int,
                   help="index of n_ref in the Float64MultiArray's data (command.type array)")


def topics_from_args(a):
    """The :class:`~fdi_ros.identification.topics.TopicMap` the options give (None: none
    given, the bag interface)."""
    keys = {"joint_states_topic": a.joint_states_topic, "command_topic": a.command_topic,
            "command_array_topic": a.command_array_topic, "motor_joint": a.motor_joint,
            "servo_joint": a.servo_joint, "command.joint": a.command_joint,
            "command.index": a.command_index}
    if a.params_file is None and a.actuator is None and all(v is None for v in keys.values()):
        return None
    return topic_map(a.params_file, a.actuator, **keys)
