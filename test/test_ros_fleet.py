"""Launch-free test of the ``fleet`` node: N actuators from one shuffled 7-joint JointState.

The node runs as a subprocess (``fdi fleet``) in the test's own ROS domain. An in-process
publisher sends, per sample, a 7-joint speed-command JointState and a 7-joint measurement
JointState whose names are shuffled in every message; three actuators carry the shipped
bags set1, set3 and set4 on different joints, a fourth names a joint that is not there.
Checked: every sample's status of each of the three equals the offline run of its bag
(``fdi_ros.evaluation.runner.run``: level, estimate and σ bit for bit, ``repr`` round trip),
the fourth is an ERROR ``filter`` status naming the missing joint (on the per-sample topic
and on /diagnostics), the node keeps running, /diagnostics carries one status per actuator
and fault with the actuator's hardware_id, and a bad parameter is a one-line error.
All waits are on conditions with timeouts. In-process (the node's publishers replaced by
recorders, its callbacks called with CDR messages): /diagnostics follows the throttle
(STALE before the first measurement, then each status at once with its own level; a
one-sample WARN at once, its drop at once, the WARN at the next periodic publication),
every parameter has a description and is read-only, a best-effort publisher makes
``"fleet: input"`` WARN, and ``~/reset`` restarts the filters and is shown on /diagnostics.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")

from fdi_ros.bagio.actuator_bag import read_actuator_bag  # noqa: E402
from fdi_ros.evaluation.runner import run  # noqa: E402
from fdi_ros.fleet.monitor import specs_from_params  # noqa: E402
from fdi_ros.nodes.harness import Listener, NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.paramfile import bag_path  # noqa: E402

pytestmark = pytest.mark.timeout(240)

ARM = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3", "gripper"]
BAGS = ["set1", "set3", "set4"]
JOINTS = [("shoulder_pan", "shoulder_lift"), ("wrist_1", "elbow"), ("gripper", "wrist_3")]
NAMES = ["base", "wrist", "tool"]


def _params():
    p = {"actuators": NAMES + ["ghost"], "diagnostics_period": 0.5,
         "pairing_timeout": 1.0,   # every sample has its command (no holding under CPU load)
         "joint_states_topic": "arm/joint_states", "command_topic": "arm/speed_command"}
    for a, (m, s) in zip(NAMES, JOINTS):
        p.update({f"{a}.motor_joint": m, f"{a}.servo_joint": s, f"{a}.command.joint": m})
    p.update({"ghost.motor_joint": "elbow", "ghost.servo_joint": "no_such_joint",
              "ghost.command.joint": "elbow"})
    return p


class Publisher:
    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("arm_sim", context=self.ctx)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.JS = JointState
        self.meas = self.node.create_publisher(JointState, "arm/joint_states", qos)
        self.cmd = self.node.create_publisher(JointState, "arm/speed_command", qos)

    def msg(self, t_ns, names, pos, vel):
        m = self.JS()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        m.name = list(names)
        m.position = [float(x) for x in pos]
        m.velocity = [float(x) for x in vel]
        return m

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _wait(pred, timeout, what):
    import time
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise TimeoutError(f"timed out waiting for {what}")


def test_fleet_node_three_actuators_equal_offline_and_a_missing_joint(ros_env, tmp_path):
    try:
        datas = [read_actuator_bag(bag_path(b)) for b in BAGS]
    except FileNotFoundError:
        pytest.skip("shipped bags not present (run 'fdi make-bags')")
    params = _params()
    pfile = write_params_file(tmp_path / "fleet.yaml", {"fleet": params})
    specs = specs_from_params({k: v for k, v in params.items() if "." in k or k == "actuators"})
    ref = []
    for s, d in zip(specs, datas):
        rr = run(d, s.config, s.make()[1].rules)
        ref.append(rr)
    lis = Listener(estimate_topics=["fdi/status"])
    pub = Publisher()
    node = NodeProcess("fleet", ["--params-file", str(pfile)], env=ros_env, log_dir=tmp_path)
    try:
        _wait(lambda: pub.meas.get_subscription_count() >= 1 and pub.cmd.get_subscription_count() >= 1
              and lis.est_subs["fdi/status"].get_publisher_count() >= 1 or node.poll() is not None,
              60, "the fleet node's subscriptions")
        assert node.poll() is None, node.output()
        rng = np.random.default_rng(11)
        K = len(datas[0].t)
        for k in range(K):
            t_ns = int(round(datas[0].t[k] * 1e9))
            pos = {j: float(rng.normal()) for j in ARM}
            vel = {j: float(rng.normal()) for j in ARM}
            cvel = {j: float(rng.normal()) for j in ARM}
            for d, (m, s) in zip(datas, JOINTS):
                vel[m], pos[s], cvel[m] = float(d.n_m[k]), float(d.s_m[k]), float(d.n_ref[k])
            order = list(rng.permutation(ARM))
            pub.cmd.publish(pub.msg(t_ns, order, [], [cvel[j] for j in order]))
            order = list(rng.permutation(ARM))
            pub.meas.publish(pub.msg(t_ns, order, [pos[j] for j in order], [vel[j] for j in order]))
        got = lambda: len(lis.estimates["fdi/status"]) >= K or node.poll() is not None  # noqa: E731
        try:
            lis.wait_for(got, 90, f"{K} fdi/status messages")
        except TimeoutError as e:
            raise AssertionError(f"{e}: got {len(lis.estimates['fdi/status'])}; node log: "
                                 f"{node.output()[-3000:]}") from None
        per = lis.estimates["fdi/status"]
        assert node.poll() is None and len(per) == K, node.output()[-3000:]
        for k, (_, msg) in enumerate(per):
            by = {s.name: s for s in msg.status}
            for a, rr in zip(NAMES, ref):
                for f, label in (("actuator_current", "actuator current"),
                                 ("position_sensor", "position sensor")):
                    s = by[f"fleet: {a} {label}"]
                    v = status_values(s)
                    i = rr.names.index(rr.params[f])
                    assert s.level[0] == rr.level[f][k], (k, a, f)
                    assert float(v["estimate"]) == rr.z[k, i], (k, a, f)
                    assert float(v["sigma"]) == rr.sigma[k, i], (k, a, f)
                    assert s.hardware_id == a
            g = by["fleet: ghost filter"]
            assert g.level[0] == 2 and "no joint 'no_such_joint'" in g.message
        # /diagnostics: one status per actuator and fault (plus the filters), the ghost ERROR
        names = {f"fleet: {a} {x}" for a in NAMES for x in ("actuator current", "position sensor", "filter")}

        def diag_names():
            return {s.name for _, _, s in lis.statuses("fleet: ")}
        lis.wait_for(lambda: names <= diag_names(), 30, "every status on /diagnostics")
        ghost = [s for _, _, s in lis.statuses("fleet: ghost filter")]
        assert any(s.level[0] == 2 and "no_such_joint" in s.message and s.hardware_id == "ghost"
                   for s in ghost)
        # set3's sensor fault: the ERROR reached /diagnostics as the worst level
        assert any(s.level[0] == 2 for _, _, s in lis.statuses("fleet: wrist position sensor"))
        assert node.poll() is None, node.output()
    finally:
        rc = node.stop()
        pub.close()
        lis.close()
    assert rc == 0, node.output()


def test_fleet_bad_parameter_is_one_line(ros_env, tmp_path):
    p = subprocess.run([sys.executable, "-m", "fdi_ros.cli", "fleet", "--ros-args", "-p",
                        "actuators:=[a]", "-p", "a.command.type:=topic"], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert err[-1].startswith("fleet: error: parameter 'a.command.type': expected one of"), p.stderr
    assert "Traceback" not in p.stderr


class _Recorder:
    def __init__(self):
        self.got = []

    def publish(self, m):
        self.got.append(m)


def _diag(rec, k=-1):
    from fdi_ros.nodes.cdr import parse_array

    _, _, sts = parse_array(rec.got[k])
    return {name: (lv, msg, v) for lv, name, msg, _, v in sts}


def test_fleet_node_in_process_diagnostics_and_read_only_parameters(ros_env, tmp_path):
    import math

    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    import fdi_ros.nodes.fleet as fl

    try:
        d = read_actuator_bag(bag_path("set4"))
    except FileNotFoundError:
        pytest.skip("shipped bags not present (run 'fdi make-bags')")
    pfile = write_params_file(tmp_path / "f.yaml", {"fleet": {
        "actuators": ["a"], "a.motor_joint": "m", "a.servo_joint": "s", "a.command.joint": "m",
        "pairing_timeout": 1.0}})
    args = ["--ros-args", "--params-file", str(pfile)]
    rclpy.init(args=["fleet"] + args)
    n = None
    try:
        n = fl._node_class()(args)
        n.status_pub, n.diag_pub = _Recorder(), _Recorder()
        # every parameter described and read-only: ros2 param set refuses it
        for name in ("actuators", "a.motor_joint", "a.command.joint", "diagnostics_period"):
            desc = n.describe_parameter(name)
            assert desc.read_only and desc.description, name
        assert "n_m" in n.describe_parameter("a.motor_joint").description
        r = n.set_parameters([Parameter("a.servo_joint", value="elbow")])[0]
        assert not r.successful and "read-only" in r.reason
        n.on_diag_timer()                          # no measurement yet: STALE at once
        assert {v[0] for v in _diag(n.diag_pub).values()} == {3}

        def msg(k, names, pos, vel):
            m = JointState()
            t_ns = d.t0_ns + int(round(d.t[k] * 1e9))
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            m.name, m.position, m.velocity = names, pos, vel
            return serialize_message(m)
        flt = "fleet: a filter"
        marks = {}
        for k in range(120):
            s_m = math.nan if k == 60 else float(d.s_m[k])
            before = len(n.diag_pub.got)
            n.on_command(msg(k, ["m"], [], [float(d.n_ref[k])]))
            n.on_measurement(msg(k, ["s", "m"], [s_m, math.nan], [math.nan, float(d.n_m[k])]))
            if len(n.diag_pub.got) > before:
                marks[k] = _diag(n.diag_pub)
        assert len(n.status_pub.got) == 120
        # the first sample: every status at once with its own level (STALE is not carried)
        assert {v[0] for v in marks[0].values()} == {0} and len(marks[0]) == 3
        lv, m60, _ = marks[60][flt]
        assert lv == 1 and "position[s] is nan" in m60, m60
        lv, m61, v = marks[61][flt]
        assert lv == 1 and v["level_now"] == "0" and "WARN since the last report" in m61
        assert v["rejected"] == "1" and v["processed"] == "61"
        n.throttle.last_pub = -1e18                # the period is due: a periodic publication
        n.on_diag_timer()
        sts = _diag(n.diag_pub)
        assert sts[flt][0] == 1 and len(sts) == 3
        n.throttle.last_pub = -1e18
        n.on_diag_timer()
        assert _diag(n.diag_pub)[flt][0] == 0
        # a best-effort (SensorDataQoS) publisher of the joint states: "fleet: input" WARN,
        # naming the override that fixes it
        import time

        from rclpy.qos import qos_profile_sensor_data

        from fdi_ros.nodes._common import NodeMonitor
        other = rclpy.create_node("driver")
        other.create_publisher(JointState, "actuator/joint_states", qos_profile_sensor_data)
        end = time.monotonic() + 20
        while n.count_publishers("/actuator/joint_states") < 1 and time.monotonic() < end:
            time.sleep(0.02)
        probs = NodeMonitor.of(n).problems()
        assert any(t == "actuator/joint_states" and "incompatible QoS" in r and "best_effort" in r
                   for t, r in probs), probs
        NodeMonitor.of(n).publish()
        st = {x.name: x for x in n.diag_pub.got[-1].status}["fleet: input"]
        assert st.level == b"\x01" and "qos_overrides./actuator/joint_states" in st.message
        other.destroy_node()
        # ~/reset: every filter restarts at the next measurement; the call is an event
        from std_srvs.srv import Trigger
        srv = next(x for x in n.services if x.srv_name.endswith("/reset"))
        resp = srv.callback(Trigger.Request(), Trigger.Response())
        assert resp.success and "restarts at the next measurement" in resp.message
        st = {x.name: x for x in n.diag_pub.got[-1].status}["fleet: reset"]
        assert st.level == b"\x00" and "reset by a ~/reset call" in st.message
        n.on_command(msg(120, ["m"], [], [float(d.n_ref[120])]))
        n.on_measurement(msg(120, ["s", "m"], [float(d.s_m[120]), math.nan], [math.nan, float(d.n_m[120])]))
        assert n.fleet.units[0].epoch_ns == d.t0_ns + int(round(d.t[120] * 1e9))   # a new filter run
        assert n.fleet.units[0].ekf.steps == 1
    finally:
        if n is not None:
            n.destroy_node()
        rclpy.try_shutdown()


def test_fleet_node_per_actuator_joint_states_topics(ros_env, tmp_path):
    """Two actuators on two JointState topics: one subscription per topic, each stream paired
    and accounted on its own (the second one's measurements lag by 25 samples), each
    actuator's every sample equal to the offline run of its bag bit for bit, and STALE per
    topic."""
    import math

    import rclpy
    from rclpy.duration import Duration
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    import fdi_ros.nodes.fleet as fl
    from fdi_ros.nodes.cdr import parse_array

    try:
        da, db = read_actuator_bag(bag_path("set4")), read_actuator_bag(bag_path("set3"))
    except FileNotFoundError:
        pytest.skip("shipped bags not present (run 'fdi make-bags')")
    params = {"actuators": ["a", "b"], "pairing_timeout": 1.0,
              "a.motor_joint": "m", "a.servo_joint": "s", "a.command.joint": "m",
              "b.motor_joint": "m2", "b.servo_joint": "s2", "b.command.joint": "m2",
              "b.joint_states_topic": "gripper/joint_states"}
    specs = specs_from_params(params)
    assert [s.joint_states_topic for s in specs] == ["", "gripper/joint_states"]
    ref = [run(d, s.config, s.make()[1].rules) for s, d in zip(specs, (da, db))]
    pfile = write_params_file(tmp_path / "f.yaml", {"fleet": params})
    args = ["--ros-args", "--params-file", str(pfile)]
    rclpy.init(args=["fleet"] + args)
    n = None
    try:
        n = fl._node_class()(args)
        n.status_pub, n.diag_pub = _Recorder(), _Recorder()
        assert [st.topic for st in n.streams] == ["actuator/joint_states", "gripper/joint_states"]
        assert [[s.name for s in st.fleet.specs] for st in n.streams] == [["a"], ["b"]]
        subs = sorted(x.topic_name for x in n.subscriptions)
        assert subs == ["/actuator/joint_states", "/actuator/speed_command", "/gripper/joint_states"]
        assert n.describe_parameter("b.joint_states_topic").read_only

        def msg(d, k, names, pos, vel):
            m = JointState()
            t_ns = d.t0_ns + int(round(d.t[k] * 1e9))
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            m.name, m.position, m.velocity = names, pos, vel
            return serialize_message(m)
        assert da.t0_ns == db.t0_ns and np.array_equal(da.t, db.t)
        K, LAG = 200, 25
        nan = math.nan
        for k in range(K + LAG):
            if k < K:
                n.on_command(msg(da, k, ["m2", "m"], [], [float(db.n_ref[k]), float(da.n_ref[k])]))
                n.on_measurement(msg(da, k, ["s", "m"], [float(da.s_m[k]), nan], [nan, float(da.n_m[k])]))
            if k >= LAG:
                j = k - LAG
                n.streams[1].on_measurement(msg(db, j, ["x", "m2", "s2"], [0.0, nan, float(db.s_m[j])],
                                                [1.0, float(db.n_m[j]), nan]))
        got = {"a": [], "b": []}
        for buf in n.status_pub.got:
            _, _, sts = parse_array(buf)
            names = {name.split(" ")[1] for _, name, _, _, _ in sts}
            assert len(names) == 1, names                    # one stream per message
            got[names.pop()].append({name: (lv, v) for lv, name, _, _, v in sts})
        for a, rr in zip(("a", "b"), ref):
            assert len(got[a]) == K, (a, len(got[a]))
            for k, by in enumerate(got[a]):
                for f, label in (("actuator_current", "actuator current"),
                                 ("position_sensor", "position sensor")):
                    lv, v = by[f"fleet: {a} {label}"]
                    i = rr.names.index(rr.params[f])
                    assert lv == rr.level[f][k], (k, a, f)
                    assert float(v["estimate"]) == rr.z[k, i], (k, a, f)
                    assert float(v["sigma"]) == rr.sigma[k, i], (k, a, f)
        assert max(ref[1].level["position_sensor"]) == 2     # set3's sensor fault, on topic b
        # pairing and loss accounting per stream
        for st in n.streams:
            c = st.stream.pairer.counts
            assert c["measurements"] == K and c["commands"] == K, (st.topic, c)
            assert st.fleet.units[0].counts["processed"] == K
        # STALE per topic: b silent (its last measurement 10 s ago), a not
        now = n.get_clock().now()
        n.streams[0].last_rx = now
        n.streams[1].last_rx = now - Duration(seconds=10)
        before = len(n.diag_pub.got)
        n.on_diag_timer()
        sts = [s for m in n.diag_pub.got[before:] for s in parse_array(m)[2]]
        stale = {name for lv, name, _, _, _ in sts if lv == 3}
        assert stale == {"fleet: b actuator current", "fleet: b position sensor", "fleet: b filter"}, sts
        assert all("on /gripper/joint_states" in m for lv, _, m, _, _ in sts if lv == 3)
    finally:
        if n is not None:
            n.destroy_node()
        rclpy.try_shutdown()
