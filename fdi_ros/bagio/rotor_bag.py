"""The rotor bag interface: simulated rotor runs as rosbag2 (MCAP) directories, and a reader.

Topics, one message per sample k (stamped, header and bag time, with the sample time):

- ``/rotor/displacements`` — ``sensor_msgs/msg/JointState``, ``name`` = the measured DOFs
  (e.g. ``[n3_y, n3_z, n9_y, n9_z]``: node number 1-based, y horizontal, z vertical),
  ``position`` = displacements [m]; ``velocity``/``effort`` empty.
- ``/rotor/shaft`` — ``sensor_msgs/msg/JointState``, ``name: [shaft]``, ``position`` = the
  shaft angle Ωt wrapped to [0, 2π) [rad] (a key-phasor), ``velocity`` = Ω [rad/s]. The
  estimator forms its known input ``u = Ω²[cos Ωt, sin Ωt]`` from it.
- ``/rotor/ground_truth`` (synthetic data only) — ``sensor_msgs/msg/JointState`` with
  ``name: [theta_c, theta_s, k_y_n2, k_z_n2, k_y_n10, k_z_n10, n2_y, n2_z, n4_y, n4_z,
  n8_y, n8_z, n10_y, n10_z]``, the true unbalance [kg·m], bearing stiffnesses [N/m] and
  displacements [m] in ``position``.
- ``/rotor/scenario`` (once, first stamp) — ``std_msgs/msg/String``: JSON of the
  :class:`~fdi_ros.sim.rotor_sim.RotorScenario` plus the bag's rate and measured DOFs.

The simulation runs at Δt = 1e-4 s; a bag keeps every ``decimate``-th sample (default 5:
2 kHz), which keeps a 1 s run under 2 MB. ROS-free (rosbags).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .actuator_bag import BagError, _ns, _typestore, joint_state, open_bag

DISPLACEMENTS = "/rotor/displacements"
SHAFT = "/rotor/shaft"
GROUND_TRUTH = "/rotor/ground_truth"
SCENARIO = "/rotor/scenario"
JS_TYPE = "sensor_msgs/msg/JointState"
TRUTH_DISP = ("n2_y", "n2_z", "n4_y", "n4_z", "n8_y", "n8_z", "n10_y", "n10_z")
TRUTH_NAMES = ("theta_c", "theta_s", "k_y_n2", "k_z_n2", "k_y_n10", "k_z_n10") + TRUTH_DISP


def write_rotor_bag(path, sim, measured, decimate: int = 5, t0_ns: int = 0) -> Path:
    """Write a :class:`~fdi_ros.sim.rotor_sim.RotorSimResult` as a bag directory."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ..models.rotor import RotorParams

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists; rosbag2 writers refuse to overwrite")
    sc = sim.scenario
    q0 = RotorParams.from_dict(sc.params)
    q1 = RotorParams.from_dict({**sc.params, **(sc.bearing_after or {})})
    Om = q0.Omega
    ts = _typestore()
    String = ts.types["std_msgs/msg/String"]
    Y = np.ascontiguousarray(sim.measure(measured))
    D = np.ascontiguousarray(sim.disp(TRUTH_DISP))
    ks0 = [q0.k_y[0], q0.k_z[0], q0.k_y[1], q0.k_z[1]]
    ks1 = [q1.k_y[0], q1.k_z[0], q1.k_y[1], q1.k_z[1]]
    meta = dict(sc.as_dict(), rate_hz=1.0 / (sc.dt * decimate), decimate=int(decimate),
                measured=list(measured), rpm=q0.rpm)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_d = w.add_connection(DISPLACEMENTS, JS_TYPE, typestore=ts)
        c_s = w.add_connection(SHAFT, JS_TYPE, typestore=ts)
        c_gt = w.add_connection(GROUND_TRUTH, JS_TYPE, typestore=ts)
        c_sc = w.add_connection(SCENARIO, "std_msgs/msg/String", typestore=ts)
        for j, k in enumerate(range(0, len(sim.t), int(decimate))):
            t = float(sim.t[k])
            t_ns = t0_ns + int(round(t * 1e9))
            if j == 0:
                w.write(c_sc, t_ns, ts.serialize_cdr(String(data=json.dumps(meta)), "std_msgs/msg/String"))
            m = joint_state(ts, t_ns, "rotor", measured, Y[k], [])
            w.write(c_d, t_ns, ts.serialize_cdr(m, JS_TYPE))
            m = joint_state(ts, t_ns, "rotor", ["shaft"], [float(np.mod(Om * t, 2 * np.pi))], [Om])
            w.write(c_s, t_ns, ts.serialize_cdr(m, JS_TYPE))
            ks = ks1 if t >= sc.event_time - 1e-12 else ks0
            m = joint_state(ts, t_ns, "rotor", TRUTH_NAMES, [*sim.theta[k], *ks, *D[k]], [])
            w.write(c_gt, t_ns, ts.serialize_cdr(m, JS_TYPE))
    return path


def shaft_input(angle, omega) -> np.ndarray:
    """Known rotor input ``u = Ω²[cos Ωt, sin Ωt]`` from the shaft topic's angle and speed."""
    angle = np.asarray(angle, float)
    omega = np.asarray(omega, float)
    return (omega * omega)[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


@dataclass
class RotorData:
    path: str
    t: np.ndarray               # [s] from the first measurement
    t0_ns: int
    names: tuple                # measured DOF names
    y: np.ndarray               # (K, ny) displacements [m]
    u: np.ndarray               # (K, 2) input Ω²[cos, sin] paired with each measurement
    truth: dict = field(default_factory=dict)
    scenario: dict | None = None


def read_rotor_bag(path) -> RotorData:
    """Read a bag that follows the rotor interface; :class:`BagError` with the reason."""
    path = Path(path)
    reader = open_bag(path)
    meas, shaft, truth, scenario, names = [], [], [], None, None
    try:
        topics = {c.topic: c for c in reader.connections}
        for need in (DISPLACEMENTS, SHAFT):
            if need not in topics:
                raise BagError(f"bag {path} has no {need} topic (topics: {sorted(topics)})")
        for conn, t_bag, raw in reader.messages(connections=list(topics.values())):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == SCENARIO:
                scenario = json.loads(msg.data)
            elif conn.topic == DISPLACEMENTS:
                names = tuple(msg.name)
                meas.append((_ns(msg, t_bag), np.asarray(msg.position, float)))
            elif conn.topic == SHAFT:
                shaft.append((_ns(msg, t_bag), float(msg.position[0]), float(msg.velocity[0])))
            elif conn.topic == GROUND_TRUTH:
                truth.append((_ns(msg, t_bag), dict(zip(msg.name, np.asarray(msg.position, float)))))
    finally:
        reader.close()
    if not meas:
        raise BagError(f"bag {path}: {DISPLACEMENTS} has no messages")
    meas.sort(key=lambda m: m[0]); shaft.sort(key=lambda m: m[0])
    t_ns = np.array([m[0] for m in meas], np.int64)
    st = np.array([s[0] for s in shaft], np.int64)
    idx = np.clip(np.searchsorted(st, t_ns, side="right") - 1, 0, None)
    ang = np.array([s[1] for s in shaft]); om = np.array([s[2] for s in shaft])
    u = shaft_input(ang[idx], om[idx])
    tr = {}
    if truth:
        by = {s: d for s, d in truth}
        for nm in TRUTH_NAMES:
            tr[nm] = np.array([by.get(int(s), {}).get(nm, np.nan) for s in t_ns])
    return RotorData(str(path), (t_ns - t_ns[0]) / 1e9, int(t_ns[0]), names,
                     np.array([m[1] for m in meas]), u, tr, scenario)
