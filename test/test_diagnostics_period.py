"""The detector's two outputs, live parameters, reset and foreign estimates, in-process.

``/diagnostics`` as diagnostic_updater publishes it (periodic, worst level since the previous
report, at once when a reported level rises, node-clock stamps) against ``fdi/status`` (every
decision, the estimate's stamp). The node is built as its process builds it (parameters from
a file and ``-p``), its two publishers replaced by recorders, its callbacks called directly
with CDR estimates (as the raw subscription hands them over) and its periodic timer's
callback called by the test: deterministic, no DDS timing. ``set_parameters`` goes through
the descriptors (read-only, ranges) and the node's on-set callback exactly as ``ros2 param
set`` does. The ``WorstLatch`` itself is tested without ROS.
"""
from __future__ import annotations

import contextlib
import math
import time
from types import SimpleNamespace

import pytest

from fdi_ros.nodes._common import WorstLatch

DT = 10_000_000          # 10 ms between estimates
T0 = 1_000_000_000       # stamp of the first


# ----------------------------------------------------------------------------- ROS-free latch
def test_latch_keeps_a_one_sample_alarm_for_the_next_report():
    lt = WorstLatch()
    assert lt.update("a", 0, 0.00, 0.1, 0.0, "ok")          # first sample: publish at once
    assert not lt.update("a", 0, 0.01, 0.2, 0.0, "ok")
    assert lt.update("a", 2, 0.02, 9.0, 4.0, "alarm")       # rises: at once
    assert not lt.update("a", 0, 0.03, 0.1, 0.0, "ok")      # falls: not at once
    lv, msg, vals = lt.report("a")
    v = dict(vals)
    assert lv == 2 and v["level_now"] == "0" and v["worst_onset"] == 0.02 and v["worst_end"] == 0.02
    assert v["peak_statistic"] == 9.0 and v["peak_estimate"] == 4.0 and "ERROR since the last report" in msg
    lt.roll()                                                # periodic report made
    lv, _, vals = lt.report("a")
    assert lv == 0 and dict(vals)["samples"] == "0"
    # an alarm that is still on at the report stays in the next window, with its onset
    lt.update("a", 2, 0.04, 5.0, 2.0, "alarm")
    lt.roll()
    lt.update("a", 2, 0.05, 6.0, 2.5, "alarm")
    lv, _, vals = lt.report("a")
    assert lv == 2 and dict(vals)["worst_onset"] == 0.04 and dict(vals)["peak_statistic"] == 6.0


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
        # /diagnostics: at once on the first sample and when the alarm rose, not when it fell
        diag = arrays(n.diag_pub)
        assert len(diag) == 2, [(st, [(nm, l) for nm, l, _, _ in s]) for st, s in diag]
        now = time.time_ns()
        for st, _ in diag:     # node clock (wall time here), not the estimate's stamp
            assert abs(st - now) < 60e9
        assert current(n.diag_pub)["actuator current"][0] == 2
        # the periodic report: still ERROR (the one-sample alarm of this period), its episode
        n.on_period()
        lv, msg, v = current(n.diag_pub)["actuator current"]
        assert lv == 2 and v["level"] == "2" and v["level_now"] == "0"
        assert float(v["worst_onset"]) == (T0 + 40 * DT) / 1e9 and float(v["peak_statistic"]) == 10.0
        assert float(v["peak_estimate"]) == 10.0 and "ERROR since the last report" in msg
        assert current(n.diag_pub)["position sensor"][0] == 0
        # the next period: back to OK
        n.on_period()
        assert current(n.diag_pub)["actuator current"][0] == 0
        assert len(arrays(n.diag_pub)) == 4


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
