"""The ROS-free fleet core (fdi_ros.fleet): joint maps, command sources, N monitors.

Checks that a 7-joint JointState whose names are shuffled between messages gives each
actuator exactly the offline run of its own data (``fdi_ros.evaluation.runner.run``: the
estimates, σ, NIS and every fault level bit for bit), for one and for three actuators on
one stream, with the command from a JointState velocity by name and from a
Float64MultiArray index; that a missing joint or a malformed message is an ERROR outcome
with the reason (never an exception); that the per-sample status bytes are exactly the
detector node's statuses (``encode_array`` of ``detector_status.status_fields``) and the
/diagnostics statuses follow the throttle (a one-sample WARN at once and at the period, a
drop at once); parameter errors naming the parameter. Deterministic (fixed seeds), no ROS.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from fdi_ros.bagio.actuator_bag import read_actuator_bag
from fdi_ros.evaluation.runner import run
from fdi_ros.fleet.jointmap import JointMap
from fdi_ros.fleet.monitor import ERROR, Fleet, FleetConfigError, specs_from_params
from fdi_ros.fleet.stream import FleetStream
from fdi_ros.fleet.status import FleetStatuses
from fdi_ros.status_throttle import StatusThrottle
from fdi_ros.paramfile import bag_path

ARM = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3", "gripper"]


def _bag(name):
    try:
        return read_actuator_bag(bag_path(name))
    except FileNotFoundError:
        pytest.skip(f"shipped bag {name} not present (run 'fdi make-bags')")


def js(t_ns, names, position, velocity):
    st = SimpleNamespace(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
    return SimpleNamespace(header=SimpleNamespace(stamp=st), name=list(names),
                           position=list(position), velocity=list(velocity), effort=[])


def arm_stream(datas, joints, seed=7):
    """Measurement and command JointStates of a 7-joint arm carrying each data set on its
    (motor, servo, command) joints; the other joints get random values; names shuffled per
    message."""
    rng = np.random.default_rng(seed)
    K = len(datas[0].t)
    meas, cmds = [], []
    for k in range(K):
        t_ns = datas[0].t0_ns + int(round(datas[0].t[k] * 1e9))
        pos = {j: float(rng.normal()) for j in ARM}
        vel = {j: float(rng.normal()) for j in ARM}
        cvel = {j: float(rng.normal()) for j in ARM}
        for d, (m, s, c) in zip(datas, joints):
            vel[m] = float(d.n_m[k])
            pos[s] = float(d.s_m[k])
            cvel[c] = float(d.n_ref[k])
        order = list(rng.permutation(ARM))
        meas.append(js(t_ns, order, [pos[j] for j in order], [vel[j] for j in order]))
        order = list(rng.permutation(ARM))
        cmds.append(js(t_ns, order, [], [cvel[j] for j in order]))
    return meas, cmds


def run_fleet(fleet, meas, cmds=None, arrays=None):
    """Every sample through the FleetStream (the node's glue): the array, the JointState
    command, then the measurement of each stamp."""
    fs = FleetStream(fleet)
    outs = []
    for k, m in enumerate(meas):
        if arrays is not None:
            fs.array(arrays[k])
        if cmds is not None and fleet.commands.uses_joint_state:
            outs += fs.command(cmds[k], now=0.0)
        outs += fs.measurement(m, now=0.0)
    return outs + fs.flush()


def assert_equals_offline(outs, k, spec, data):
    rr = run(data, spec.config, spec.make()[1].rules)
    assert len(outs) == len(rr.t)
    names = rr.names
    for i, (t, o) in enumerate(outs):
        oc = o[k]
        assert not rr.rejected[i]
        assert oc.result is not None, oc.problem
        assert np.array_equal(oc.result.z, rr.z[i]), f"sample {i}: z differs"
        assert np.array_equal(oc.result.sigma, rr.sigma[i])
        assert oc.result.nis == rr.nis[i] or (math.isnan(oc.result.nis) and math.isnan(rr.nis[i]))
        for s in oc.statuses:
            assert s.level == rr.level[s.fault][i], f"sample {i} {s.fault}"
            st = rr.stat[s.fault][i]
            assert s.statistic == st or (math.isnan(s.statistic) and math.isnan(st))
    assert tuple(names) == tuple(outs[0][1][k].result.names)
    return rr


def test_jointmap_reresolves_and_explains():
    jm = JointMap([("velocity", "elbow"), ("position", "wrist_3")])
    v, why = jm.extract(js(0, ARM, range(7), [10.0 + i for i in range(7)]))
    assert v.tolist() == [12.0, 5.0] and why == [None, None]
    rev = ARM[::-1]
    v, why = jm.extract(js(0, rev, range(7), [10.0 + i for i in range(7)]))
    assert v.tolist() == [14.0, 1.0] and jm.resolutions == 2
    v, why = jm.extract(js(0, ARM[:5], range(5), range(5)))
    assert math.isnan(v[1]) and why[1].startswith("no joint 'wrist_3' in joint_states name")
    assert why[0] is None and v[0] == 2.0
    v, why = jm.extract(js(0, ARM, range(7), range(3)))
    assert why[0] == "velocity has 3 values for 7 names" and why[1] is None
    v, why = jm.extract(js(0, ARM, [math.nan] * 7, range(7)))
    assert why[1] == "position[wrist_3] is nan" and math.isnan(v[1])


def test_default_single_actuator_on_the_shipped_bag_topics():
    """No parameters: one actuator on joints motor/servo, command JointState velocity[motor]
    (the shipped bags' layout), equal to the offline run."""
    d = _bag("set3")
    specs = specs_from_params({})
    assert [s.name for s in specs] == ["actuator"] and specs[0].hardware_id == "industrial_actuator"
    fleet = Fleet(specs)
    meas = [js(int(round(t * 1e9)), ["motor", "servo"], [math.nan, s], [n, math.nan])
            for t, n, s in zip(d.t, d.n_m, d.s_m)]
    cmds = [js(int(round(t * 1e9)), ["motor"], [], [u]) for t, u in zip(d.t, d.n_ref)]
    outs = run_fleet(fleet, meas, cmds)
    rr = assert_equals_offline(outs, 0, specs[0], d)
    assert rr.level["position_sensor"].max() == 2      # set3 has a sensor fault: an alarm


def test_seven_joint_shuffled_stream_three_actuators_equal_offline():
    datas = [_bag("set1"), _bag("set3"), _bag("set4")]
    joints = [("shoulder_pan", "shoulder_lift", "shoulder_pan"),
              ("wrist_1", "elbow", "wrist_1"),
              ("gripper", "wrist_3", "gripper")]
    params = {"actuators": ["base", "wrist", "tool"]}
    for a, (m, s, c) in zip(params["actuators"], joints):
        params.update({f"{a}.motor_joint": m, f"{a}.servo_joint": s, f"{a}.command.type": "joint_state",
                       f"{a}.command.joint": c})
    specs = specs_from_params(params)
    assert [s.hardware_id for s in specs] == ["base", "wrist", "tool"]
    fleet = Fleet(specs)
    meas, cmds = arm_stream(datas, joints)
    assert len({tuple(m.name) for m in meas}) > 100        # the order really changes
    outs = run_fleet(fleet, meas, cmds)
    for k, d in enumerate(datas):
        assert_equals_offline(outs, k, specs[k], d)
    assert fleet.jmap.resolutions > 100


def test_float64multiarray_command_source_equals_offline():
    datas = [_bag("set2"), _bag("set4")]
    params = {"actuators": ["left", "right"],
              "left.motor_joint": "elbow", "left.servo_joint": "wrist_2",
              "left.command.type": "array", "left.command.index": 4,
              "right.motor_joint": "wrist_3", "right.servo_joint": "wrist_3",
              "right.command.type": "array", "right.command.index": 0}
    specs = specs_from_params(params)
    fleet = Fleet(specs)
    meas, _ = arm_stream(datas, [("elbow", "wrist_2", "elbow"), ("wrist_3", "wrist_3", "wrist_3")])
    rng = np.random.default_rng(3)
    arrays = []
    for k in range(len(meas)):
        a = rng.normal(size=6)
        a[4], a[0] = datas[0].n_ref[k], datas[1].n_ref[k]
        arrays.append(a)
    outs = run_fleet(fleet, meas, arrays=arrays)
    for k, d in enumerate(datas):
        assert_equals_offline(outs, k, specs[k], d)


def test_missing_joint_is_an_error_outcome_with_the_reason():
    d = _bag("set1")
    specs = specs_from_params({"actuators": ["a", "b"], "a.motor_joint": "elbow",
                               "a.servo_joint": "wrist_1", "a.command.joint": "elbow",
                               "b.motor_joint": "no_such_joint", "b.servo_joint": "wrist_1",
                               "b.command.type": "array", "b.command.index": 9})
    fleet = Fleet(specs)
    meas, cmds = arm_stream([d], [("elbow", "wrist_1", "elbow")])
    outs = run_fleet(fleet, meas[:20], cmds[:20], arrays=[np.zeros(3)] * 20)
    assert len(outs) == 20
    for _, o in outs:
        assert o[0].result is not None
        b = o[1]
        assert b.result is None and b.level in (1, 2)
    # the command index beyond the array is the first reason (no command yet)
    assert outs[0][1][1].problem == "Float64MultiArray command has 3 values, no index 9"
    # a valid command, the joint still missing: ERROR naming the joint
    fleet2 = Fleet(specs)
    outs = run_fleet(fleet2, meas[:5], cmds[:5], arrays=[np.zeros(10)] * 5)
    b = outs[-1][1][1]
    assert b.level == ERROR and b.problem.startswith("no joint 'no_such_joint' in joint_states name")


def _detector_node_bytes(fs, fleet, t_ns, outcomes):
    """``fdi/status`` of one sample as the detector node writes each actuator's statuses
    (``status_fields`` + ``to_tuple`` + ``encode_array``), named as the fleet names them."""
    from fdi_ros.nodes.cdr import encode_array
    from fdi_ros.nodes.detector_status import index_rules, status_fields, to_tuple

    sts = []
    for oc in outcomes:
        u = fleet.units[oc.index]
        if oc.statuses is None:
            _, name, hw = fs.filters[oc.index]
            sts.append((oc.level, name, oc.problem, hw, [("level", str(oc.level))]))
            continue
        node = SimpleNamespace(rules=index_rules(u.det), epoch_ns=u.epoch_ns, prefix="x",
                               p={"hardware_id": u.spec.hardware_id})
        for st in oc.statuses:
            f = to_tuple(status_fields(node, st))
            sts.append((f[0], fs.rows[oc.index][st.fault].name) + f[2:])
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return encode_array(sec, nsec, sts)


def test_status_bytes_are_the_detector_nodes_statuses():
    """Every sample's fdi/status bytes of three actuators (set1, set3 with its sensor ERROR
    and alarm messages, set4) and of one that rejects every sample (a missing joint), byte
    for byte the detector node's encoding of the same decisions."""
    from fdi_ros.nodes.cdr import parse_array

    datas = [_bag("set1"), _bag("set3"), _bag("set4")]
    joints = [("shoulder_pan", "shoulder_lift", "shoulder_pan"), ("wrist_1", "elbow", "wrist_1"),
              ("gripper", "wrist_3", "gripper")]
    params = {"actuators": ["base", "wrist", "tool", "ghost"], "ghost.motor_joint": "elbow",
              "ghost.servo_joint": "no_such_joint", "ghost.command.joint": "elbow",
              "wrist.detector.position_sensor.rule": "cusum"}
    for a, (m, sv, c) in zip(params["actuators"], joints):
        params.update({f"{a}.motor_joint": m, f"{a}.servo_joint": sv, f"{a}.command.joint": c})
    fleet = Fleet(specs_from_params(params))
    fs = FleetStatuses("fleet", fleet, StatusThrottle(1.0))
    meas, cmds = arm_stream(datas, joints)
    stream = FleetStream(fleet)
    n = levels = 0
    for m, c in zip(meas, cmds):
        for t_ns, outcomes in stream.command(c, 0.0) + stream.measurement(m, 0.0):
            got, _ = fs.sample(t_ns, outcomes)
            assert got == _detector_node_bytes(fs, fleet, t_ns, outcomes), n
            n += 1
            levels |= {s[0] for s in parse_array(got)[2]} == {0, 2}
    assert n == len(meas) and levels          # OK and ERROR statuses among them
    assert fs.sample(0, outcomes, encode=False)[0] is None


def test_status_bytes_with_rule_values_and_a_rejected_sample():
    """A status with the rule's own values (the ambiguity candidates: the generic path) before
    a plain one and a rejected actuator's filter status: still the detector node's bytes."""
    import dataclasses

    from fdi_ros.detection.detector import FaultStatus
    from fdi_ros.fleet.monitor import Outcome
    from fdi_ros.nodes.cdr import parse_array

    fleet = Fleet(specs_from_params({"actuators": ["a", "b"]}))
    fs = FleetStatuses("fleet", fleet, StatusThrottle(1.0))
    fleet.units[0].epoch_ns = 10**9
    r = fleet.units[0].det.rules[0]
    s1 = FaultStatus(r.fault, r.label, r.param, 1, True, -0.5, 0.1, 5.0, 3.0, 0.25, "ambiguous",
                     1.0, False, 0.3, {"candidate_f_a": -0.5, "candidate_Q_l": 0.25})
    s2 = dataclasses.replace(s1, values={}, message="plain", onset=None, level=0)
    outcomes = [Outcome(0, 1.0, [s1, s2], None), Outcome(1, math.nan, None, None, "no joint 'x'", 2)]
    got, changed = fs.sample(2 * 10**9 + 5, outcomes)
    assert got == _detector_node_bytes(fs, fleet, 2 * 10**9 + 5, outcomes)
    sts = parse_array(got)[2]
    assert sts[0][4]["candidate_Q_l"] == "0.25" and sts[0][4]["onset"] == "1.25"
    assert sts[2][0] == 2 and sts[2][2] == "no joint 'x'"
    assert set(changed) == {(0, r.fault), (0, ""), (1, "")}


def test_diagnostics_follow_the_throttle():
    """A one-sample NaN measurement of one actuator: its filter status WARN at once, the
    drop published at once with level_now OK, the WARN at the next periodic publication,
    OK at the one after; the fault statuses carry the detector values and the episode."""
    d = _bag("set4")
    fleet = Fleet(specs_from_params({"actuators": ["a"]}))
    th = StatusThrottle(1.0)
    fs = FleetStatuses("fleet", fleet, th)
    stream = FleetStream(fleet)
    pubs = []
    th.due(d.t0_ns / 1e9)
    assert d.t[250] - d.t[0] > 2.0
    for k in range(251):
        t_ns = d.t0_ns + int(round(d.t[k] * 1e9))
        s_m = math.nan if k == 60 else float(d.s_m[k])
        m = js(t_ns, ["motor", "servo"], [math.nan, s_m], [float(d.n_m[k]), math.nan])
        c = js(t_ns, ["motor"], [], [float(d.n_ref[k])])
        for ts, outcomes in stream.command(c, 0.0) + stream.measurement(m, 0.0):
            _, changed = fs.sample(ts, outcomes)
            if changed:
                pubs.append((k, "now", {st[1]: st for st in fs.diagnostics(changed)}))
        if th.due(t_ns / 1e9):
            pubs.append((k, "period", {st[1]: st for st in fs.diagnostics(th.keys())}))
            th.roll()
    flt = "fleet: a filter"
    # the first sample: every status at once
    assert pubs[0][0] == 0 and set(pubs[0][2]) == {flt, "fleet: a actuator current",
                                                   "fleet: a position sensor"}
    warn = [p for p in pubs if flt in p[2] and p[2][flt][0] == 1]
    assert warn[0][0] == 60 and warn[0][1] == "now" and "servo" in warn[0][2][flt][2]
    drop = warn[1]
    v = dict(drop[2][flt][4])
    assert drop[0] == 61 and drop[1] == "now" and v["level_now"] == "0" and v["level"] == "1"
    assert "WARN since the last report" in drop[2][flt][2] and v["rejected"] == "1"
    assert float(v["worst_onset"]) == (d.t0_ns + int(round(d.t[60] * 1e9))) / 1e9
    periodic = [p for p in pubs if p[1] == "period"]
    assert periodic[0][0] > 61 and periodic[0][2][flt][0] == 1
    assert periodic[1][2][flt][0] == 0
    st = periodic[1][2]["fleet: a position sensor"]
    v = dict(st[4])
    assert st[3] == "a" and v["rule"] and float(v["sigma"]) > 0
    assert {"level_now", "worst_onset", "peak_statistic", "samples"} <= set(v)


@pytest.mark.parametrize("params, needle", [
    ({"actuators": "left"}, "parameter 'actuators': expected a non-empty list"),
    ({"actuators": ["a", "a"]}, "parameter 'actuators': names repeated"),
    ({"actuators": ["a"], "b.motor_joint": "x"}, "parameter 'b.motor_joint': 'b' is not in actuators"),
    ({"actuators": ["a"], "a.motorjoint": "x"}, "parameter 'a.motorjoint': unknown actuator setting"),
    ({"actuators": ["a"], "a.command.type": "topic"}, "parameter 'a.command.type': expected one of"),
    ({"actuators": ["a"], "a.command.type": "array"}, "parameter 'a.command.index': expected the index"),
    ({"actuators": ["a"], "a.preset": "nope"}, "parameter 'a.preset': no estimator parameter file"),
    ({"actuators": ["a"], "a.preset": "rotor"}, "rotor preset"),
    ({"actuators": ["a"], "a.estimator.R": [1.0]}, "parameter 'a.estimator': R"),
    ({"actuators": ["a"], "a.detector.position_sensor.C": -1.0}, "parameter 'a.detector': position_sensor.C"),
    ({"actuators": ["a", "b"], "a.hardware_id": "x", "b.hardware_id": "x"}, "parameter 'b.hardware_id'"),
    ({"actuators": ["a"], "a.joint_states_topic": 3}, "parameter 'a.joint_states_topic': expected a topic"),
])
def test_parameter_errors_name_the_parameter(params, needle):
    with pytest.raises(FleetConfigError) as e:
        specs_from_params(params)
    assert needle in str(e.value), str(e.value)


def test_actuators_grouped_by_joint_states_topic():
    from fdi_ros.fleet.monitor import topic_groups

    specs = specs_from_params({"actuators": ["a", "b", "c", "d"],
                               "b.joint_states_topic": "left/joint_states",
                               "c.joint_states_topic": "actuator/joint_states",
                               "d.joint_states_topic": "left/joint_states"})
    groups = topic_groups(specs, "actuator/joint_states")
    assert [(t, [s.name for s in g]) for t, g in groups] == [
        ("actuator/joint_states", ["a", "c"]), ("left/joint_states", ["b", "d"])]
    one = topic_groups(specs_from_params({}), "actuator/joint_states")
    assert [(t, [s.name for s in g]) for t, g in one] == [("actuator/joint_states", ["actuator"])]
