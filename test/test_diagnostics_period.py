"""The detector's two outputs, live parameters, reset and foreign estimates, in-process.

``/diagnostics`` as diagnostic_updater publishes it (periodic, worst level since the previous
report, at once when a reported level rises, node-clock stamps) against ``fdi/status`` (every
decision, the estimate's stamp). The node is built as its process builds it (parameters from
a file and ``-p``), its two publishers replaced by recorders, its callbacks called directly
with CDR estimates (as the raw subscription hands them over) and its periodic timer's
callback called by the test: deterministic, no DDS timing. ``set_parameters`` goes through
the descriptors (read-only, ranges) and the node's on-set callback exactly as ``ros2 param
set`` does. The ``StatusThrottle`` itself (the rule of the detector and fleet nodes) is
tested without ROS: a one-sample ERROR at any phase is seen by a reader that samples the
latest status once per second at any phase, and a drop is published at once.
"""
from __future__ import annotations

import contextlib
import math
import time
from types import SimpleNamespace

import pytest

from fdi_ros.status_throttle import StatusThrottle

DT = 10_000_000          # 10 ms between estimates
T0 = 1_000_000_000       # stamp of the first


# ----------------------------------------------------------------------------- ROS-free throttle
def publisher(th, levels, t0=0.0, dt=0.01, stats=None):
    """A node's loop: one sample of status "a" every ``dt`` s with ``levels[i]``, published at
    once when :meth:`offer` says so and every period (:meth:`due`, :meth:`roll`). → the
    publications [(time, level, message, {values})] and the at-once ones."""
    pubs, at_once = [], []
    for i, lv in enumerate(levels):
        t = t0 + i * dt
        if th.due(t):
            pubs.append((t,) + _rep(th))
            th.roll()
        st = float(i) if stats is None else stats[i]
        if th.offer("a", lv, t, st, 10.0 * st, f"level {lv} at {i}"):
            pubs.append((t,) + _rep(th))
            at_once.append(pubs[-1])
    return pubs, at_once


def _rep(th):
    lv, msg, vals = th.report("a")
    return lv, msg, dict(vals)


def latest(pubs, t):
    """What a reader that shows the latest status sees at time t."""
    seen = [p for p in pubs if p[0] <= t]
    return seen[-1][1] if seen else None


@pytest.mark.parametrize("period", [1.0, 0.5])
def test_one_sample_error_is_seen_by_a_1hz_reader_at_any_phase(period):
    """100 Hz samples, one ERROR sample at each of the 100 phases of a second; a reader
    that shows the latest status once per period (at the default 1.0 s: diagnostic_aggregator,
    rqt_robot_monitor at 1 Hz) at each of 20 phases sees the ERROR every time."""
    for phase in range(100):
        levels = [0] * 500
        levels[150 + phase] = 2
        th = StatusThrottle(period)
        pubs, at_once = publisher(th, levels)
        # at once on both level changes: the rise and the drop
        t_err, t_drop = (150 + phase) * 0.01, (151 + phase) * 0.01
        rise = [p for p in at_once if abs(p[0] - t_err) < 1e-9]
        drop = [p for p in at_once if abs(p[0] - t_drop) < 1e-9]
        assert rise and rise[0][1] == 2 and rise[0][3]["level_now"] == "2"
        # the drop is on the topic at once: level_now and the message say OK, the level
        # stays the window's worst (else the alarm would be visible for one sample only)
        assert drop and drop[0][1] == 2 and drop[0][3]["level_now"] == "0", drop
        assert "ERROR since the last report" in drop[0][2] and "now OK: level 0" in drop[0][2]
        for r0 in range(20):
            reads = [latest(pubs, (r0 / 20 + m) * period) for m in range(int(4 / period))]
            assert 2 in reads, (phase, r0, reads)
        # the ERROR is the published level for at least one period, then OK again
        t_ok = min(p[0] for p in pubs if p[0] > t_err and p[1] == 0)
        assert t_ok - t_err >= period - 1e-9 and latest(pubs, 4.99) == 0


def test_episode_values_and_a_level_held_across_periods():
    th = StatusThrottle(1.0)
    assert th.due(0.0) is False                              # the first call starts the period
    assert th.offer("a", 0, 0.00, 0.1, 0.0, "ok") is True    # a status's first sample: at once
    assert th.offer("a", 0, 0.01, 0.2, 0.0, "ok") is False
    assert th.offer("a", 2, 0.02, 9.0, 4.0, "alarm") is True      # rise: at once
    assert th.offer("a", 2, 0.03, 12.0, 5.0, "alarm peak") is False
    assert th.offer("a", 1, 0.04, 2.0, 1.0, "warn") is True       # drop: at once
    lv, msg, v = _rep(th)
    assert lv == 2 and v["level_now"] == "1" and v["worst_onset"] == 0.02 and v["worst_end"] == 0.03
    assert v["peak_statistic"] == 12.0 and v["peak_time"] == 0.03 and v["peak_estimate"] == 5.0
    assert v["samples"] == "5"
    assert msg == "ERROR since the last report, from t=0.020 to 0.030 s: alarm peak; now WARN: warn"
    assert th.due(0.5) is False and th.due(1.0) is True
    th.roll()                                                # periodic publication made
    lv, msg, v = _rep(th)
    assert lv == 1 and v["samples"] == "0" and msg == "warn" and v["worst_onset"] == 0.04
    # an alarm still on at a periodic publication stays in the next window, onset kept
    th.offer("a", 2, 1.10, 5.0, 2.0, "alarm")
    th.roll()
    lv, _, v = _rep(th)
    assert lv == 2 and v["worst_onset"] == 1.10 and v["peak_statistic"] == 5.0
    th.offer("a", 2, 1.20, 6.0, 2.5, "alarm")
    th.offer("a", 0, 1.30, 0.0, 0.0, "ok")
    lv, _, v = _rep(th)
    assert lv == 2 and v["worst_onset"] == 1.10 and v["peak_statistic"] == 6.0 and v["level_now"] == "0"
    th.roll()
    assert _rep(th)[0] == 0 and "a" in th and "b" not in th and th.keys() == ["a"]
    # a status without a statistic (NaN) has no peak; STALE is a level like the others
    assert th.offer("b", 3, 2.0, message="no data") is True
    lv, msg, v = th.report("b")
    v = dict(v)
    assert lv == 3 and msg == "no data" and math.isnan(v["peak_statistic"]) and math.isnan(v["peak_time"])
    # ... but not latched: the first sample after it shows its own level at once
    assert th.offer("b", 2, 2.5, 4.0, 1.0, "alarm") is True
    assert th.report("b")[0] == 2 and dict(th.report("b")[2])["worst_onset"] == 2.5
    assert th.offer("b", 0, 2.6, 0.0, 0.0, "ok") is True and th.report("b")[0] == 2   # latched
    with pytest.raises(ValueError, match="diagnostics_period"):
        StatusThrottle(0.0)


# ----------------------------------------------------------------------------- the node
class Recorder:
    def __init__(self):
        self.got = []

    def publish(self, m):
        self.got.append(m)

    def get_subscription_count(self):
        return 0


def arrays(rec):
    """Recorded messages (CDR bytes or typed) as [(stamp_ns, [(name, level, message, {k: v})])]."""
    from fdi_ros.nodes.cdr import parse_array

    out = []
    for m in rec.got:
        if isinstance(m, (bytes, bytearray, memoryview)):
            sec, nsec, sts = parse_array(bytes(m))
            out.append((sec * 10**9 + nsec, [(s[1], s[0], s[2], dict(s[4])) for s in sts]))
        else:
            out.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                        [(s.name, s.level[0], s.message, {kv.key: kv.value for kv in s.values})
                         for s in m.status]))
    return out


DETECTOR = {"faults": ["actuator_current", "position_sensor"],
            "actuator_current.param": "f_a", "actuator_current.rule": "threshold",
            "actuator_current.C": 3.0, "actuator_current.warmup": 0.0,
            "position_sensor.param": "f_s", "position_sensor.rule": "threshold",
            "position_sensor.C": 3.0, "position_sensor.warmup": 0.0}


@contextlib.contextmanager
def detector_node(tmp_path, extra=()):
    import rclpy

    import fdi_ros.nodes.detector as det
    from fdi_ros.nodes.harness import write_params_file

    f = write_params_file(tmp_path / "det.yaml", {"detector": DETECTOR})
    args = ["--ros-args", "--params-file", str(f), *extra]
    rclpy.init(args=["detector"] + args)
    n = None
    try:
        n = det._node_class()(args)
        n.pub, n.diag_pub = Recorder(), Recorder()
        yield n
    finally:
        if n is not None:
            n.destroy_node()
        rclpy.try_shutdown()


def estimate(k, f_a=0.0, f_s=0.0, epoch=T0, reset=None):
    """The CDR bytes of estimate k (stamp T0 + k·DT) of a filter run starting at ``epoch``."""
    from fdi_ros.nodes._common import encode_estimate_cdr

    import numpy as np
    st = T0 + k * DT
    r = SimpleNamespace(names=["f_a", "f_s"], output_names=["n_m", "s0"], z=np.array([f_a, f_s]),
                        sigma=np.array([1.0, 1.0]), S=np.eye(2), innovation=np.zeros(2), nis=1.0,
                        t=(st - epoch) / 1e9, reset=(st == epoch) if reset is None else reset,
                        guard_tripped=False)
    return encode_estimate_cdr(st // 10**9, st % 10**9, r, "industrial_actuator", epoch_ns=epoch)


def feed(n, k, seq, **kw):
    n.on_raw_estimate(estimate(k, **kw), {"publication_sequence_number": seq})


def current(rec, k=-1):
    """{fault label: (level, message, values)} of the k-th recorded array."""
    _, sts = arrays(rec)[k]
    return {name.split(": ", 1)[1]: (lv, msg, v) for name, lv, msg, v in sts}


def test_diagnostics_period_worst_level_and_stamps(ros_env, tmp_path):
    with detector_node(tmp_path) as n:
        assert n.p["diagnostics_period"] == 1.0 and n.p["status_topic"] == "fdi/status"
        for k in range(100):
            feed(n, k, k + 1, f_a=10.0 if k == 40 else 0.0)
        dec = arrays(n.pub)
        # every decision on fdi/status, stamped with the estimate's stamp
        assert [st for st, _ in dec] == [T0 + k * DT for k in range(100)]
        lv = [dict((nm, l) for nm, l, _, _ in sts)["detector: actuator current"] for _, sts in dec]
        assert lv[40] == 2 and lv.count(2) == 1
        # /diagnostics: at once on the first sample and on each level change: the rise and
        # the drop
        diag = arrays(n.diag_pub)
        assert len(diag) == 3, [(st, [(nm, l) for nm, l, _, _ in s]) for st, s in diag]
        now = time.time_ns()
        for st, _ in diag:     # node clock (wall time here), not the estimate's stamp
            assert abs(st - now) < 60e9
        assert current(n.diag_pub, 1)["actuator current"][0] == 2
        # the drop, published at once: the level stays this window's worst (ERROR), the
        # sample's level and the message say OK
        lv, msg, v = current(n.diag_pub, 2)["actuator current"]
        assert lv == 2 and v["level_now"] == "0" and "; now OK: " in msg, (lv, msg)
        # the periodic publication: still ERROR (the one-sample alarm of this period), its episode
        n.on_period()
        lv, msg, v = current(n.diag_pub)["actuator current"]
        assert lv == 2 and v["level"] == "2" and v["level_now"] == "0"
        assert float(v["worst_onset"]) == (T0 + 40 * DT) / 1e9 and float(v["peak_statistic"]) == 10.0
        assert float(v["peak_estimate"]) == 10.0 and "ERROR since the last report" in msg
        assert v["samples"] == "100"
        assert current(n.diag_pub)["position sensor"][0] == 0
        # the next period: back to OK
        n.on_period()
        assert current(n.diag_pub)["actuator current"][0] == 0
        assert len(arrays(n.diag_pub)) == 5


def test_stale_is_a_level_of_the_throttle(ros_env, tmp_path):
    """No estimate for stale_timeout: STALE at once on /diagnostics, held while none comes;
    the first estimate after it is published at once with its own level (STALE is not
    latched into the data's window), a one-sample alarm after it is latched as usual."""
    from rclpy.duration import Duration

    with detector_node(tmp_path) as n:
        n.on_timer()                                        # just started: not STALE yet
        assert n.diag_pub.got == []
        n.last_rx = n.get_clock().now() - Duration(seconds=10)
        n.on_timer()
        sts = current(n.diag_pub)
        assert {k: v[0] for k, v in sts.items()} == {"actuator current": 3, "position sensor": 3}
        assert "no estimate received yet" in sts["actuator current"][1]
        assert math.isnan(float(sts["actuator current"][2]["estimate"]))
        assert [lv for _, sts_ in arrays(n.pub) for _, lv, _, _ in sts_] == [3, 3]   # fdi/status too
        n.on_period()
        assert current(n.diag_pub)["actuator current"][0] == 3
        k = len(n.diag_pub.got)
        feed(n, 0, 1, f_a=0.0)                               # data again: at once
        assert len(n.diag_pub.got) == k + 1
        lv, msg, v = current(n.diag_pub)["actuator current"]
        assert lv == 0 and v["level_now"] == "0" and v["samples"] == "1" and "STALE" not in msg
        feed(n, 1, 2, f_a=10.0)
        feed(n, 2, 3, f_a=0.0)
        lv, _, v = current(n.diag_pub)["actuator current"]
        assert lv == 2 and v["level_now"] == "0"
        n.on_period()
        assert current(n.diag_pub)["actuator current"][0] == 2
        n.on_period()
        assert current(n.diag_pub)["actuator current"][0] == 0


def _set(n, name, value):
    from rclpy.parameter import Parameter

    return n.set_parameters([Parameter(name, value=value)])[0]


def test_live_rule_parameters_apply_from_the_next_sample(ros_env, tmp_path):
    with detector_node(tmp_path) as n:
        feed(n, 0, 1, f_a=0.0)
        feed(n, 1, 2, f_a=5.0)                                   # 5σ > C = 3: ERROR
        assert current(n.pub)["actuator current"][0] == 2
        # a threshold: applied from the next sample, the state kept (no reset)
        r = _set(n, "actuator_current.C", 8.0)
        assert r.successful, r.reason
        assert n.get_parameter("actuator_current.C").value == 8.0
        feed(n, 2, 3, f_a=7.0)
        assert current(n.pub)["actuator current"][0] == 1       # 7 > 0.8·8: WARN, no alarm
        assert n.resets == 0
        # persistence: two exceedances now needed
        assert _set(n, "actuator_current.C", 3.0).successful
        assert _set(n, "actuator_current.on_count", 2).successful
        feed(n, 3, 4, f_a=0.0)
        feed(n, 4, 5, f_a=5.0)
        assert current(n.pub)["actuator current"][0] == 1       # confirming
        feed(n, 5, 6, f_a=5.0)
        assert current(n.pub)["actuator current"][0] == 2
        # the rule itself: a CUSUM with a high decision level does not alarm at once
        assert _set(n, "actuator_current.rule", "cusum").successful
        assert _set(n, "actuator_current.h", 100.0).successful
        feed(n, 6, 7, f_a=0.0)
        feed(n, 7, 8, f_a=5.0)
        lv, _, v = current(n.pub)["actuator current"]
        assert v["rule"] == "cusum" and float(v["statistic_threshold"]) == 100.0
        # node-level live value
        assert _set(n, "stale_timeout", 3.0).successful and n.p["stale_timeout"] == 3.0
        # refused: an invalid value (same validation as at start-up, the reason named) ...
        r = _set(n, "actuator_current.C", -1.0)                 # the descriptor's range
        assert not r.successful and "actuator_current.C" in r.reason, r.reason
        r = _set(n, "actuator_current.C", "high")               # the core's check
        assert not r.successful and "actuator_current.C: must be a number >= 0" in r.reason, r.reason
        r = _set(n, "position_sensor.step_gate", 5.0)           # a rule across settings
        assert not r.successful and "set step_gate_param" in r.reason, r.reason
        assert n.get_parameter("actuator_current.C").value == 3.0
        r = _set(n, "actuator_current.rule", "magic")
        assert not r.successful and "actuator_current.rule" in r.reason
        r = _set(n, "position_sensor.on_count", 0)
        assert not r.successful                             # the descriptor's range (>= 1)
        r = _set(n, "stale_timeout", 0.0)
        assert not r.successful and "stale_timeout" in r.reason
        # ... and read-only ones (start-up only)
        for name, value in (("faults", ["actuator_current"]), ("estimate_topic", "x"),
                            ("qos_depth", 5), ("allow_reset", False), ("diagnostics_period", 0.5)):
            r = _set(n, name, value)
            assert not r.successful and "read-only" in r.reason, (name, r.reason)


def test_descriptors(ros_env, tmp_path):
    with detector_node(tmp_path) as n:
        d = n.describe_parameter("actuator_current.C")
        assert not d.read_only and d.description and d.floating_point_range[0].from_value == 0.0
        d = n.describe_parameter("qos_depth")
        assert d.read_only and d.integer_range[0].from_value == 1 and "depth" in d.description
        d = n.describe_parameter("stale_timeout")
        assert not d.read_only and "unit s" in d.description
        for name in n._parameters:
            if name in ("use_sim_time", "start_type_description_service") or name.startswith("qos_overrides."):
                continue
            assert n.describe_parameter(name).description, name


def _reset_srv(n):
    return next(s for s in n.services if s.srv_name.endswith("/reset"))


def test_reset_service_is_an_event_and_can_be_refused(ros_env, tmp_path):
    from std_srvs.srv import Trigger

    with detector_node(tmp_path) as n:
        feed(n, 0, 1, f_a=0.0)
        feed(n, 1, 2, f_a=5.0)
        assert current(n.pub)["actuator current"][0] == 2
        before = len(n.diag_pub.got)
        resp = _reset_srv(n).callback(Trigger.Request(), Trigger.Response())
        assert resp.success
        new = arrays(n.diag_pub)[before:]
        msgs = [(nm, msg) for _, sts in new for nm, _, msg, _ in sts]
        assert any(nm == "detector: actuator current" and "decision state reset (~/reset" in msg
                   for nm, msg in msgs), msgs
        assert any(nm == "detector: reset" and "reset by a ~/reset call" in msg for nm, msg in msgs), msgs
        assert n.resets == 1
        feed(n, 2, 3, f_a=0.0)                                    # the alarm was cleared
        assert current(n.pub)["actuator current"][0] == 0
    with detector_node(tmp_path, ["-p", "allow_reset:=false"]) as n:
        feed(n, 0, 1, f_a=0.0)
        resp = _reset_srv(n).callback(Trigger.Request(), Trigger.Response())
        assert not resp.success and "allow_reset" in resp.message
        assert n.resets == 0
        msgs = [(nm, lv, msg) for _, sts in arrays(n.diag_pub) for nm, lv, msg, _ in sts]
        assert any(nm == "detector: reset" and lv == 1 and "refused" in msg for nm, lv, msg in msgs), msgs


def test_foreign_epoch_does_not_cut_an_alarm_short(ros_env, tmp_path):
    with detector_node(tmp_path) as n:
        for k in range(10):
            feed(n, k, 100 + k, f_a=0.0)
        for k in range(10, 20):
            feed(n, k, 100 + k, f_a=6.0)                         # a real alarm from 0.10 s on
        onset = current(n.pub)["actuator current"][2]["onset"]
        # another publisher's estimate of another filter run (its own sequence numbers)
        n.on_raw_estimate(estimate(20, f_a=0.0, epoch=T0 + 20 * DT), {"publication_sequence_number": 7})
        assert n.foreign == 1 and n.resets == 0
        for k in range(21, 30):
            feed(n, k, 100 + k - 1, f_a=6.0)
            lv, _, v = current(n.pub)["actuator current"]
            assert lv == 2 and v["onset"] == onset, (k, lv, v["onset"], onset)
        # the followed publisher restarting its filter (next sequence number) is followed
        feed(n, 30, 129, f_a=0.0, epoch=T0 + 30 * DT)
        assert n.resets == 1 and current(n.pub)["actuator current"][0] == 0
        n.on_period()
        v = current(n.diag_pub)["actuator current"][2]
        assert v["foreign_estimates"] == "1" and v["resets"] == "1" and "filter restarted" in v["last_reset"]
