"""Launch-free tests of the estimator node's input QoS, input silence and status publication.

The estimator runs in process (as ``_inprocess.estimator_node`` builds it) with its
``/diagnostics`` publisher replaced by a recorder, next to a ``driver`` node in the same
context that publishes the measurement and command topics; one executor spins both, and
every wait is on a condition with a timeout. Checked:

- a SensorDataQoS (best-effort) publisher of ``actuator/joint_states`` turns
  ``"estimator: input"`` WARN at once, naming the incompatible QoS and the
  ``qos_overrides./actuator/joint_states.subscription.reliability:=best_effort`` fix, and no
  measurement is received;
- with that override given to the estimator, the same publisher's measurements are received,
  every one gives an estimate, and the ``input`` and ``filter`` statuses are OK;
- with ``input_timeout:=0.5`` and no messages, ``input`` turns WARN naming the silent topic;
  the first messages turn it OK at once, silence again WARN ("since the last one");
- the ``filter`` status goes through the ``StatusThrottle``: a rejected measurement is
  published WARN in the measurement's own callback, the periodic publication keeps the
  window's worst, the next one is OK, and a detector disappearing/reappearing is published
  at once.
"""
from __future__ import annotations

import contextlib
import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

pytestmark = pytest.mark.timeout(180)

N = 60
T_NS = 10_000_000
T0 = 1_000_000_000
MEAS = "/actuator/joint_states"
FIX = "qos_overrides./actuator/joint_states.subscription.reliability:=best_effort"


class Recorder:
    def __init__(self):
        self.got = []

    def publish(self, m):
        self.got.append(m)


def statuses(rec, name, start=0):
    """[(level, message, {key: value})] of the recorded statuses called ``name``."""
    return [(s.level[0], s.message, {kv.key: kv.value for kv in s.values})
            for m in rec.got[start:] for s in m.status if s.name == name]


@pytest.fixture(scope="module")
def data():
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.paramfile import bag_path

    try:
        d = read_actuator_bag(bag_path("set4"))
    except FileNotFoundError:
        pytest.skip("shipped bags not present (run 'fdi make-bags')")
    return (np.asarray(d.n_m[:N], float), np.asarray(d.s_m[:N], float),
            np.asarray(d.n_ref[:N], float))


@contextlib.contextmanager
def estimator(*params):
    """(estimator node, driver node, spin(pred, timeout, what)) in one fresh context."""
    from rclpy.executors import SingleThreadedExecutor

    import fdi_ros.nodes.estimator as est

    args = ["--ros-args", "-p", "diagnostics_period:=100.0"]
    for p in params:
        args += ["-p", p]
    rclpy.init(args=["estimator"] + args)
    n = drv = ex = None
    try:
        n = est.Estimator(args)
        n.diag_pub = Recorder()                  # before anything is published
        drv = rclpy.create_node("driver")
        ex = SingleThreadedExecutor()
        ex.add_node(n)
        ex.add_node(drv)

        def spin(pred, timeout, what):
            end = time.monotonic() + timeout
            while True:
                if pred():
                    return
                if time.monotonic() > end:
                    raise TimeoutError(f"timed out waiting for {what}")
                ex.spin_once(timeout_sec=0.02)
        yield n, drv, spin
    finally:
        if ex is not None:
            ex.shutdown()
        for x in (drv, n):
            if x is not None:
                x.destroy_node()
        rclpy.try_shutdown()


def js(t_ns, names, pos, vel):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.name, m.position, m.velocity = list(names), [float(x) for x in pos], [float(x) for x in vel]
    return m


def reliable(depth=1000):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)


def test_best_effort_publisher_is_named_with_the_override_that_fixes_it(ros_env, data):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    with estimator("input_timeout:=60.0") as (n, drv, spin):
        assert n.meas_sub.qos_profile.reliability.name == "RELIABLE"
        pub = drv.create_publisher(JointState, "actuator/joint_states", qos_profile_sensor_data)

        def warned():
            return any(lv == 1 and "incompatible QoS" in msg and FIX in msg
                       for lv, msg, _ in statuses(n.diag_pub, "estimator: input"))
        spin(warned, 30, "the input status WARN naming the incompatible QoS")
        lv, msg, v = [x for x in statuses(n.diag_pub, "estimator: input") if x[0] == 1][0]
        assert f"1 publisher(s) of {MEAS} with incompatible QoS (reliability)" in msg, msg
        assert v["actuator/joint_states.incompatible_publishers"] == "1"
        assert v["actuator/joint_states.reliability"] == "reliable"
        n_m, s_m, _ = data
        for k in range(5):
            pub.publish(js(T0 + k * T_NS, ["motor", "servo"], [math.nan, s_m[k]], [n_m[k], math.nan]))
        end = time.monotonic() + 0.5           # a window in which a match would deliver them
        spin(lambda: time.monotonic() > end, 5, "a short spin")
        assert n.counts["measurements"] == 0
        # the periodic publication keeps it WARN
        n.publish_status()
        from fdi_ros.nodes._common import NodeMonitor
        NodeMonitor.of(n).publish()
        assert statuses(n.diag_pub, "estimator: input")[-1][0] == 1


def test_best_effort_override_receives_the_measurements_and_is_ok(ros_env, data):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from fdi_ros.nodes._common import NodeMonitor

    with estimator("input_timeout:=60.0", FIX[:-len(":=best_effort")] + ":=best_effort") as (n, drv, spin):
        assert n.meas_sub.qos_profile.reliability.name == "BEST_EFFORT"
        assert n.cmd_sub.qos_profile.reliability.name == "RELIABLE"
        meas = drv.create_publisher(JointState, "actuator/joint_states", qos_profile_sensor_data)
        cmd = drv.create_publisher(JointState, "actuator/speed_command", reliable())
        got = []
        drv.create_subscription(DiagnosticArray, "fdi/estimate", got.append, reliable())
        spin(lambda: n.meas_sub.get_publisher_count() >= 1 and n.cmd_sub.get_publisher_count() >= 1
             and n.pub.get_subscription_count() >= 1, 30, "matching")
        n_m, s_m, n_ref = data
        for k in range(N):
            t = T0 + k * T_NS
            cmd.publish(js(t, ["motor"], [], [n_ref[k]]))
            spin(lambda: n.counts["commands"] > k, 10, f"command {k}")
            meas.publish(js(t, ["motor", "servo"], [math.nan, s_m[k]], [n_m[k], math.nan]))
            try:   # best effort: a lost sample is allowed, not waited for forever
                spin(lambda: n.counts["measurements"] >= k + 1, 5, f"measurement {k}")
            except TimeoutError:
                pass
        spin(lambda: len(got) >= n.counts["processed"], 10, "every estimate")
        m = n.counts["measurements"]
        assert m >= N // 2, n.counts
        assert n.counts["processed"] == m and len(got) == m, n.counts
        n.check_subscribers()
        n.publish_status()
        NodeMonitor.of(n).publish()
        lv, msg, v = statuses(n.diag_pub, "estimator: input")[-1]
        assert lv == 0 and msg == "inputs received", msg
        assert v["actuator/joint_states.reliability"] == "best_effort"
        assert v["actuator/joint_states.incompatible_publishers"] == "0"
        assert int(v["actuator/joint_states.messages"]) == m
        lv, msg, v = statuses(n.diag_pub, "estimator: filter")[-1]
        assert lv == 0 and msg.startswith("filtering at"), msg
        assert v["estimate_subscribers"] == "1"


def test_input_timeout_warns_and_clears_at_once(ros_env, data):
    from sensor_msgs.msg import JointState

    with estimator("input_timeout:=0.5") as (n, drv, spin):
        meas = drv.create_publisher(JointState, "actuator/joint_states", reliable())
        cmd = drv.create_publisher(JointState, "actuator/speed_command", reliable())

        def last_input():
            sts = statuses(n.diag_pub, "estimator: input")
            return sts[-1] if sts else (None, "", {})
        spin(lambda: last_input()[0] == 1 and "no message on" in last_input()[1], 20,
             "the input status WARN for silence")
        lv, msg, v = last_input()
        assert float(v["actuator/joint_states.silent_s"]) >= 0.5, v
        assert f"no message on {MEAS} for " in msg and "since start" in msg, msg
        assert "no message on /actuator/speed_command" in msg, msg
        assert v["input_timeout"] == "0.5"
        spin(lambda: n.meas_sub.get_publisher_count() >= 1 and n.cmd_sub.get_publisher_count() >= 1,
             30, "matching")
        before = len(n.diag_pub.got)
        n_m, s_m, n_ref = data
        for k in range(3):
            t = T0 + k * T_NS
            cmd.publish(js(t, ["motor"], [], [n_ref[k]]))
            meas.publish(js(t, ["motor", "servo"], [math.nan, s_m[k]], [n_m[k], math.nan]))
        # OK at once on the messages (diagnostics_period is 100 s: no periodic publication);
        # the level published stays the window's worst (WARN), level_now says OK
        spin(lambda: last_input()[2].get("level_now") == "0", 10, "the input status OK at once")
        assert len(n.diag_pub.got) > before
        lv, msg, v = last_input()
        assert lv == 1 and "now OK: inputs received" in msg, msg
        n.publish_status()
        from fdi_ros.nodes._common import NodeMonitor
        NodeMonitor.of(n).publish()             # the periodic publication: the window's WARN,
        NodeMonitor.of(n).publish()             # then OK
        assert last_input()[:2] == (0, "inputs received"), last_input()
        t_last = time.monotonic()
        spin(lambda: last_input()[0] == 1, 20, "the input status WARN after the messages stopped")
        assert time.monotonic() - t_last >= 0.45
        lv, msg, v = last_input()
        assert "since the last one" in msg and float(v["actuator/joint_states.silent_s"]) >= 0.5, msg
        assert n.counts["processed"] >= 2


def test_filter_status_level_changes_are_published_at_once(ros_env, data):
    from fdi_ros.nodes.adapters import RawJointState, _Header, _Stamp

    def raw(t_ns, names, pos, vel):
        return RawJointState(_Header(_Stamp(t_ns // 10**9, t_ns % 10**9), "actuator"),
                             names, pos, vel, ())

    class Pub:
        topic_name = "/fdi/estimate"

        def __init__(self):
            self.subs, self.got = 1, []

        def publish(self, m):
            self.got.append(m)

        def get_subscription_count(self):
            return self.subs

    with estimator("input_timeout:=60.0") as (n, drv, spin):
        n.pub = Pub()
        rec = n.diag_pub
        n_m, s_m, n_ref = data

        def sample(k, bad=False):
            t = T0 + k * T_NS
            n.on_command(raw(t, ["motor"], (), (n_ref[k],)))
            n.on_measurement(raw(t, ["motor", "servo"], (math.nan, math.nan if bad else s_m[k]),
                                 (n_m[k], math.nan)))

        for k in range(20):
            sample(k)
        assert statuses(rec, "estimator: filter") == []      # no change, no period yet
        before = len(rec.got)
        sample(20, bad=True)                                 # a rejected measurement
        sts = statuses(rec, "estimator: filter", before)
        assert len(sts) == 1 and sts[0][0] == 1 and "1 rejected" in sts[0][1], sts
        before = len(rec.got)
        for k in range(21, 40):                              # same level: nothing at once
            sample(k)
        assert statuses(rec, "estimator: filter", before) == []
        n.publish_status()                                   # the window's worst
        lv, msg, v = statuses(rec, "estimator: filter")[-1]
        assert lv == 1 and "1 rejected" in msg and v["processed"] == "39", (lv, msg)
        for k in range(40, 50):
            sample(k)
        n.publish_status()                                   # a window without problems
        lv, msg, v = statuses(rec, "estimator: filter")[-1]
        assert lv == 0 and msg.startswith("filtering at") and v["level_now"] == "0", msg
        # the detector goes away: WARN at once; it comes back: published at once (level_now OK)
        n.pub.subs = 0
        before = len(rec.got)
        n.check_subscribers()
        sts = statuses(rec, "estimator: filter", before)
        assert len(sts) == 1 and sts[0][0] == 1 and "no detector subscribed" in sts[0][1], sts
        n.pub.subs = 1
        before = len(rec.got)
        n.check_subscribers()
        sts = statuses(rec, "estimator: filter", before)
        assert len(sts) == 1 and sts[0][2]["level_now"] == "0" and "now OK" in sts[0][1], sts
        n.check_subscribers()                                # no change: nothing
        assert len(rec.got) == before + 1
        assert len(n.pub.got) == 49                          # every accepted sample estimated
