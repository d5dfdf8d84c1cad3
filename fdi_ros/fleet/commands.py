"""Where an actuator's speed command n_ref comes from: a JointState velocity or an array index.

Two kinds of command stream are common on a robot:

- a stamped ``sensor_msgs/JointState`` whose ``velocity`` carries the speed command of
  each joint by name (the shipped bags: ``actuator/speed_command``, joint ``motor``);
  :class:`JointStateCommand`. Its commands are paired with the measurements by stamp (the
  command of the same or latest earlier stamp, as offline; :mod:`.stream`).
- a ``std_msgs/Float64MultiArray`` (what ros2_control's forward command controllers take,
  e.g. ``/forward_velocity_controller/commands``), one value per joint by position;
  :class:`ArrayCommand`. The message has no header, so it carries no stamp: the command in
  force at a measurement is the latest array received before that measurement, as the
  controller itself holds the latest command until the next one.

``CommandSet`` reads the commands of every actuator from one message of each stream: a
float array with NaN where an actuator's command is missing (a joint not in the message, an
index beyond ``data``, a non-finite value), with the reason per actuator. A missing command
is later replaced by the actuator's last valid one (held), as offline. ROS-free.
"""
from __future__ import annotations

import math

import numpy as np

from .jointmap import JointMap

KINDS = ("joint_state", "array")


class CommandConfigError(ValueError):
    """A command source is configured wrongly; the message names the parameter."""


class JointStateCommand:
    kind = "joint_state"

    def __init__(self, joint: str):
        self.joint = joint

    def describe(self) -> str:
        return f"velocity[{self.joint}] of the JointState command"


class ArrayCommand:
    kind = "array"

    def __init__(self, index: int):
        self.index = index

    def describe(self) -> str:
        return f"data[{self.index}] of the Float64MultiArray command"


def command_source(prefix: str, d: dict, default_joint: str):
    """The source described by ``{type, joint, index}`` (``<prefix>.command.*``)."""
    kind = d.get("type", "joint_state")
    if kind not in KINDS:
        raise CommandConfigError(f"{prefix}.command.type: expected one of {', '.join(KINDS)}, "
                                 f"got {kind!r}")
    if kind == "joint_state":
        j = d.get("joint", default_joint)
        if not isinstance(j, str) or not j:
            raise CommandConfigError(f"{prefix}.command.joint: expected the joint name whose "
                                     f"velocity is the speed command, got {j!r}")
        return JointStateCommand(j)
    i = d.get("index")
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise CommandConfigError(f"{prefix}.command.index: expected the index (an integer >= 0) "
                                 f"of the actuator's command in the Float64MultiArray's data, "
                                 f"got {i!r}")
    return ArrayCommand(i)


class CommandSet:
    """The command of each of N actuators from the JointState and the array streams."""

    def __init__(self, sources):
        self.sources = list(sources)
        self.js_slots = np.array([k for k, s in enumerate(self.sources) if s.kind == "joint_state"],
                                 np.int64)
        self.arr_slots = np.array([k for k, s in enumerate(self.sources) if s.kind == "array"],
                                  np.int64)
        self.arr_index = np.array([self.sources[k].index for k in self.arr_slots], np.int64)
        self.jmap = JointMap([("velocity", self.sources[k].joint) for k in self.js_slots])
        n = len(self.sources)
        self.n = n
        self._js_only = len(self.js_slots) == n      # every command from the JointState
        # the latest array received (held) and why each array slot is missing
        self._arr = np.full(len(self.arr_slots), math.nan)
        self._arr_why = ["no Float64MultiArray command received yet"] * len(self.arr_slots)

    @property
    def uses_joint_state(self) -> bool:
        return len(self.js_slots) > 0

    @property
    def uses_array(self) -> bool:
        return len(self.arr_slots) > 0

    def from_joint_state(self, msg):
        """(values for the JointState-sourced actuators, reasons) of one command message."""
        return self.jmap.extract(msg)

    def on_array(self, data) -> None:
        """Store the latest Float64MultiArray ``data`` (the command in force from now on)."""
        a = np.asarray(data, float).reshape(-1)
        n = a.size
        ok = self.arr_index < n
        v = np.full(len(self.arr_slots), math.nan)
        v[ok] = a[self.arr_index[ok]]
        why = []
        for k, i in enumerate(self.arr_index):
            if i >= n:
                why.append(f"Float64MultiArray command has {n} values, no index {int(i)}")
            elif not math.isfinite(v[k]):
                why.append(f"Float64MultiArray command data[{int(i)}] is {v[k]}")
            else:
                why.append(None)
        self._arr = v
        self._arr_why = why

    def snapshot(self):
        """The array command in force now (kept with a measurement until it is paired)."""
        return self._arr, self._arr_why

    def assemble(self, js_values=None, js_why=None, arrays=None):
        """(U (N,), reasons (N,)) for one measurement: the paired JointState command's values
        (``js_values``; None: no JointState command at or before it) and the array command
        in force when the measurement arrived (``arrays``, a :meth:`snapshot`; None: now)."""
        if self._js_only and js_values is not None:
            return np.array(js_values, float), list(js_why)
        U = np.full(self.n, math.nan)
        why = [None] * self.n
        if len(self.js_slots):
            if js_values is None:
                for k in self.js_slots:
                    why[k] = "no JointState speed command at or before the measurement"
            else:
                U[self.js_slots] = js_values
                for k, w in zip(self.js_slots, js_why):
                    why[k] = w
        if len(self.arr_slots):
            arr, arr_why = self.snapshot() if arrays is None else arrays
            U[self.arr_slots] = arr
            for k, w in zip(self.arr_slots, arr_why):
                why[k] = w
        return U, why
