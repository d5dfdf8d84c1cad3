"""The actuator bag interface: write simulated data sets as rosbag2 (MCAP), read any such bag.

Topics, one message per sample k, stamped (header and bag time) with the sample time:

- ``/actuator/joint_states`` — ``sensor_msgs/msg/JointState``, ``name: [motor, servo]``,
  ``velocity: [n_m measured, NaN]``, ``position: [NaN, s_m measured]``, ``effort: []``.
- ``/actuator/speed_command`` — ``sensor_msgs/msg/JointState``, ``name: [motor]``,
  ``velocity: [n_ref]``: the speed command computed at that sample, applied until the next.
- ``/actuator/ground_truth`` (synthetic data only) — ``sensor_msgs/msg/JointState`` with
  ``name: [f_a, f_s, Q_l, n_f, i2, n_m, n_l, s0, s_l]`` and the true values in ``position``.
- ``/actuator/scenario`` (optional, once, first stamp) — ``std_msgs/msg/String``: JSON of the
  simulator scenario (fault onsets and windows), for exact delay scoring. For a
  continuous-operation run (``fdi make-bags --shift``) it is a
  :class:`~fdi_ros.sim.shift.ShiftScenario` (``"kind": "shift"``) whose ``episodes`` list
  every fault and load episode (kind, onset, end, size); :func:`fault_episodes` returns them.

Written with rosbags, so the bags have the ``ros2`` profile and ``ros2msg`` schemas that
Foxglove and PlotJuggler open directly. Reading uses rosbags' AnyReader (MCAP or sqlite3).
This module is ROS-free.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

JOINT_STATES = "/actuator/joint_states"
SPEED_COMMAND = "/actuator/speed_command"
GROUND_TRUTH = "/actuator/ground_truth"
SCENARIO = "/actuator/scenario"
JS_TYPE = "sensor_msgs/msg/JointState"
TRUTH_NAMES = ("f_a", "f_s", "Q_l", "n_f", "i2", "n_m", "n_l", "s0", "s_l")


class BagError(ValueError):
    """A bag is missing, unreadable or does not follow the interface."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _stamp(ts, t_ns: int):
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def joint_state(ts, t_ns: int, frame: str, names, position, velocity, effort=()):
    JointState = ts.types[JS_TYPE]
    Header = ts.types["std_msgs/msg/Header"]
    return JointState(
        header=Header(stamp=_stamp(ts, t_ns), frame_id=frame),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def write_sim_bag(path, sim, storage: str = "mcap", t0_ns: int = 0) -> Path:
    """Write a :class:`~fdi_ros.sim.actuator_sim.SimResult` as a bag directory at ``path``."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists; rosbag2 writers refuse to overwrite")
    ts = _typestore()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    String = ts.types["std_msgs/msg/String"]
    nan = float("nan")
    with Writer(path, version=9, storage_plugin=plugin) as w:
        c_js = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        c_cmd = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        c_gt = w.add_connection(GROUND_TRUTH, JS_TYPE, typestore=ts)
        c_sc = w.add_connection(SCENARIO, "std_msgs/msg/String", typestore=ts)
        for k, t in enumerate(sim.t):
            t_ns = t0_ns + int(round(t * 1e9))
            if k == 0:
                msg = String(data=json.dumps(sim.scenario.to_dict()))
                w.write(c_sc, t_ns, ts.serialize_cdr(msg, "std_msgs/msg/String"))
            m = joint_state(ts, t_ns, "actuator", ["motor", "servo"], [nan, sim.s_m_meas[k]],
                            [sim.n_m_meas[k], nan])
            w.write(c_js, t_ns, ts.serialize_cdr(m, JS_TYPE))
            m = joint_state(ts, t_ns, "actuator", ["motor"], [], [sim.n_ref[k]])
            w.write(c_cmd, t_ns, ts.serialize_cdr(m, JS_TYPE))
            truth = [sim.f_a[k], sim.f_s[k], sim.Q_l[k], *sim.x_true[k]]
            m = joint_state(ts, t_ns, "actuator", TRUTH_NAMES, truth, [])
            w.write(c_gt, t_ns, ts.serialize_cdr(m, JS_TYPE))
    return path


@dataclass
class ActuatorData:
    """Measurements of one bag, aligned on the measurement stamps (times from the first)."""

    path: str
    t: np.ndarray                 # [s], first measurement = 0
    t0_ns: int                    # stamp of the first measurement
    n_m: np.ndarray               # measured motor speed
    s_m: np.ndarray               # measured position (unscaled)
    n_ref: np.ndarray             # command paired with each measurement (same or latest earlier)
    truth: dict = field(default_factory=dict)   # name -> array aligned on t (if present)
    scenario: dict | None = None
    flagged: np.ndarray | None = None            # samples with malformed content

    def fault_windows(self) -> dict:
        """Fault windows (onset, end) in seconds from the first measurement.

        From the scenario metadata if present, otherwise from the ground-truth topic
        (first to last sample where the true fault is non-zero)."""
        out = {"actuator_current": None, "position_sensor": None}
        if self.scenario and self.scenario.get("kind") == "shift":
            out.update(_shift_scenario(self).fault_windows())   # first episode of each fault
            return out
        if self.scenario:
            from ..sim.scenario import Scenario
            w = Scenario.from_dict(self.scenario).fault_windows()
            out.update(w)
            return out
        for fault, key in (("actuator_current", "f_a"), ("position_sensor", "f_s")):
            v = self.truth.get(key)
            if v is None:
                continue
            nz = np.flatnonzero(np.abs(v) > 0)
            if nz.size:
                out[fault] = (float(self.t[nz[0]]), float(self.t[nz[-1]]))
        return out


def _shift_scenario(data):
    from ..sim.shift import ShiftScenario
    try:
        return ShiftScenario.from_dict(data.scenario)
    except (TypeError, ValueError, KeyError) as e:
        raise BagError(f"bag {data.path}: {SCENARIO} holds a malformed shift scenario: {e}") from None


def _runs(t, v):
    """(onset, end, size) of each maximal run of non-zero values; end = the first zero
    sample's time (or one sample past the last)."""
    nz = np.abs(np.nan_to_num(v)) > 0
    out = []
    k, K = 0, len(v)
    dt = float(np.median(np.diff(t))) if K > 1 else 0.0
    while k < K:
        if nz[k]:
            j = k
            while j + 1 < K and nz[j + 1]:
                j += 1
            seg = v[k:j + 1]
            size = float(seg[np.argmax(np.abs(seg))])
            end = float(t[j + 1]) if j + 1 < K else float(t[j]) + dt
            out.append((float(t[k]), end, size))
            k = j + 1
        else:
            k += 1
    return out


def fault_episodes(data) -> dict:
    """Ground-truth episodes of a bag (:class:`ActuatorData`) or a simulation: kind
    (``actuator_current``, ``position_sensor``, ``load``) -> list of dicts with ``onset``,
    ``end`` (seconds from the first sample; the fault is present on [onset, end)), ``size``
    and ``tags``. From the shift scenario if the bag has one, from a 3 s data set's scenario
    (one episode per fault, its window; the load step), else from the ground-truth topic
    (each maximal run of non-zero f_a, f_s, Q_l). Kinds without ground truth are absent."""
    scen = getattr(data, "scenario", None)
    if hasattr(scen, "fault_episodes"):          # a SimResult of a shift scenario
        return scen.fault_episodes()
    if isinstance(scen, dict) and scen.get("kind") == "shift":
        return _shift_scenario(data).fault_episodes()
    if scen is not None:
        from ..sim.scenario import Scenario
        s = scen if isinstance(scen, Scenario) else Scenario.from_dict(scen)
        out = {}
        for f, w in s.fault_windows().items():
            size = s.F_a if f == "actuator_current" else s.F_s
            out[f] = [] if w is None else [{"onset": float(w[0]), "end": float(w[1]), "size": float(size),
                                            "tags": []}]
        out["load"] = [] if s.Q_l == 0 else [{"onset": float(s.load_on), "end": float(min(s.load_off, s.duration)),
                                              "size": float(s.Q_l), "tags": []}]
        return out
    truth = getattr(data, "truth", None) or {}
    out = {}
    for kind, key in (("actuator_current", "f_a"), ("position_sensor", "f_s"), ("load", "Q_l")):
        if key in truth:
            out[kind] = [{"onset": a, "end": b, "size": c, "tags": []}
                         for a, b, c in _runs(np.asarray(data.t, float), np.asarray(truth[key], float))]
    return out


def _ns(msg, t_bag: int) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def open_bag(path):
    """An opened rosbags ``AnyReader`` (MCAP or sqlite3), or :class:`BagError` with the reason."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as e:  # rosbags raises several unrelated types for corrupt bags
        raise BagError(f"cannot open bag {path}: {e}") from None
    return reader


def read_actuator_bag(path) -> ActuatorData:
    """Read a bag that follows the interface; raise :class:`BagError` with a clear reason."""
    path = Path(path)
    reader = open_bag(path)
    try:
        topics = {c.topic: c for c in reader.connections}
        for need in (JOINT_STATES, SPEED_COMMAND):
            if need not in topics:
                raise BagError(f"bag {path} has no {need} topic (topics: {sorted(topics)})")
        meas, stream, truth, scenario = [], [], [], None
        try:
            for conn, t_bag, raw in reader.messages(connections=list(topics.values())):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == SCENARIO:
                    try:
                        scenario = json.loads(msg.data)
                    except (ValueError, AttributeError):
                        scenario = None
                    continue
                if conn.topic not in (JOINT_STATES, SPEED_COMMAND, GROUND_TRUTH):
                    continue
                if conn.msgtype != JS_TYPE:
                    raise BagError(f"bag {path}: {conn.topic} has type {conn.msgtype}, expected {JS_TYPE}")
                stamp = _ns(msg, t_bag)
                if conn.topic == JOINT_STATES:
                    meas.append((stamp, _measurement(msg)))
                    stream.append(("m", stamp, meas[-1][1]))
                elif conn.topic == SPEED_COMMAND:
                    stream.append(("c", stamp, _command(msg)))
                else:
                    truth.append((stamp, dict(zip(msg.name, np.asarray(msg.position, float)))))
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"bag {path} is corrupt or truncated: {e}") from None
    finally:
        reader.close()
    if not meas:
        raise BagError(f"bag {path}: {JOINT_STATES} has no messages")
    t_ns, Y, n_ref = pair_bag_stream(path, stream, meas)
    t0 = int(t_ns[0])
    t = (t_ns - t0) / 1e9
    tr = {}
    if truth:
        by_stamp = {s: d for s, d in truth}
        for name in TRUTH_NAMES:
            tr[name] = np.array([by_stamp.get(int(s), {}).get(name, np.nan) for s in t_ns], float)
    flagged = ~np.all(np.isfinite(Y), axis=1)
    return ActuatorData(path=str(path), t=t, t0_ns=t0, n_m=Y[:, 0], s_m=Y[:, 1], n_ref=n_ref,
                        truth=tr, scenario=scenario, flagged=flagged)


def pair_bag_stream(path, stream, meas, max_gap: float = 1.0):
    """Pair a bag's measurements with its commands in the recorded order, through the
    estimator node's :class:`~fdi_ros.pairing.StreamPairer` (online equals offline by
    construction): each measurement gets the command of the same or latest earlier stamp of
    its timeline (a malformed one holds the last valid one, none at all: NaN). Repeated,
    out-of-order and off-timeline measurements are left out, as the node drops them; a bag
    with more than one timeline (looped or concatenated) is refused. → (t_ns, Y, n_ref)."""
    from ..pairing import PairingConfig, StreamPairer, pair_offline

    ts = np.array(sorted(m[0] for m in meas), np.int64)
    d = np.diff(ts)
    d = d[d > 0]
    T = float(np.median(d)) / 1e9 if d.size else 0.01
    cfg = PairingConfig(sample_time=T, max_gap=max_gap)
    items = [(kind, t, (v, bool(np.all(np.isfinite(v)))) if kind == "m" else v)
             for kind, t, v in stream]
    p = pair_offline(items, StreamPairer(cfg, valid=math.isfinite))
    if len(p.starts) > 1:
        jumps = ", ".join(f"{p.t_ns[p.starts[i - 1][0]] / 1e9:.3f} s -> {e / 1e9:.3f} s"
                          for i, (_, e, _) in enumerate(p.starts[1:], 1))
        raise BagError(f"bag {path}: {JOINT_STATES} has {len(p.starts)} timelines (stamps jump: "
                       f"{jumps}; a looped or concatenated recording): evaluate each part alone")
    if not p.t_ns:
        raise BagError(f"bag {path}: no usable {JOINT_STATES} message ({p.counts})")
    t_ns = np.array(p.t_ns, np.int64)
    Y = np.array(p.values, float).reshape(len(t_ns), 2)
    n_ref = np.array([math.nan if u is None else u for u in p.u], float)
    return t_ns, Y, n_ref


def _measurement(msg):
    """(n_m, s_m) from a joint_states message; NaN where the message is malformed."""
    names = list(msg.name)
    vel = np.asarray(msg.velocity, float)
    pos = np.asarray(msg.position, float)
    try:
        im, iserv = names.index("motor"), names.index("servo")
        n_m = float(vel[im]) if im < vel.size else math.nan
        s_m = float(pos[iserv]) if iserv < pos.size else math.nan
    except ValueError:
        return (math.nan, math.nan)
    if vel.size != len(names) or pos.size != len(names):
        return (math.nan, math.nan)
    return (n_m, s_m)


def measurement_problem(msg) -> str | None:
    """Why a joint_states message gives no usable measurement, in words (None if it does):
    a missing name, arrays not matching the names, a non-finite value. Names may come in
    any order: values are picked by name (``velocity[motor]``, ``position[servo]``)."""
    names = list(msg.name)
    for need in ("motor", "servo"):
        if need not in names:
            return f"no '{need}' in name {names}"
    for field in ("velocity", "position"):
        n = len(getattr(msg, field))
        if n != len(names):
            return f"{field} has {n} values for {len(names)} names {names}"
    n_m = float(msg.velocity[names.index("motor")])
    s_m = float(msg.position[names.index("servo")])
    if not math.isfinite(n_m):
        return f"velocity[motor] is {n_m}"
    if not math.isfinite(s_m):
        return f"position[servo] is {s_m}"
    return None


def _command(msg):
    names = list(msg.name)
    vel = np.asarray(msg.velocity, float)
    if "motor" not in names or vel.size != len(names):
        return math.nan
    return float(vel[names.index("motor")])
