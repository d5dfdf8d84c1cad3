"""The composed pair (``fdi pair``: estimator + detector nodes in one process, one executor).

Reuses the harness of test_ros_pipeline: the pair on shipped bags at 10× gives the offline
run's /diagnostics levels and estimates bit for bit, in the root namespace and moved by
``-r __ns:=``, with the intra-process handoff (default) and without (``intra_process:=false``);
with the handoff every estimate is diagnosed once (its DDS copy recognised and skipped, counted
in the estimator's status), an estimate from another publisher on the topic is still
diagnosed, STALE, the reset service and the bad-input bag behave as with separate nodes; a
bad parameter in either section gives the standalone node's one-line error and exit code 2
(no hang); scheduling parameters that disagree between the sections are refused; pinned to
one CPU (``cpu_affinity``) every thread is on it and the diagnoses are unchanged. Each test
runs in its own ROS domain (conftest); waits are on conditions.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from collections import Counter

import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.nodes.reference import bag_stamps  # noqa: E402
from test_ros_pipeline import (DETECTOR, Pipeline, _bag, assert_replay_ok, assert_same,  # noqa: E402
                               estimator_params, reference)
from test_ros_pipeline import test_reset_service as _reset_service_check  # noqa: E402
from test_ros_pipeline import test_stale_after_replay_stops as _stale_check  # noqa: E402

pytestmark = pytest.mark.timeout(120)


class PairPipeline(Pipeline):
    """Pipeline with one ``pair`` process per namespace instead of estimator + detector."""

    def __init__(self, tmp, namespaces=("",), extra_args=()):
        self._started = set()
        super().__init__(tmp, namespaces=namespaces, extra_args=extra_args)

    def start(self, node, ns=""):
        if ns in self._started:          # Pipeline starts "estimator" then "detector": one pair
            return self.procs[(ns, "pair")]
        self._started.add(ns)
        p = NodeProcess("pair", ["--params-file", str(self.pfile)] + self.extra + self.ns_args(ns),
                        log_dir=self.tmp, name=f"{ns or 'root'}_pair")
        self.procs[(ns, "pair")] = p
        return p


@pytest.fixture(scope="module")
def pair(ros_module_env, tmp_path_factory):
    p = PairPipeline(tmp_path_factory.mktemp("pair"))
    yield p
    codes = p.close()
    assert all(c == 0 for c in codes.values()), f"the pair did not exit cleanly on SIGINT: {codes}"


def estimator_status(p, ns=""):
    st = p.listener.statuses((ns + "/" if ns else "") + "estimator: filter")
    return status_values(st[-1][2]) if st else {}


def copies_done(p, ns="", handed=None):
    """Wait until every estimate handed over in the pair came back over DDS and was skipped
    (the estimator's status counters): after that no duplicate can still be on its way."""
    def done():
        v = estimator_status(p, ns)
        n = int(v.get("intra_process_handed", "-1"))
        return (handed is None or n >= handed) and n == int(v.get("intra_process_copies_skipped", "-2")) \
            + int(v.get("intra_process_copies_lost", "0")) and v
    return p.listener.wait_for(done, 30, "the DDS copies of the handed-over estimates")


def assert_once(p, mark, ns=""):
    """Every detector status (but STALE) since ``mark`` once per stamp and name."""
    c = Counter((st, s.name) for _, st, s in p.listener.statuses((ns + "/" if ns else "") + "detector: ",
                                                                   since=mark, source="decisions") if s.level != b"\x03")
    dup = sorted(k for k, n in c.items() if n > 1)
    assert not dup, f"{len(dup)} statuses published more than once, e.g. {dup[:3]}"
    return c


@pytest.mark.parametrize("name", ["set4", "set3", "set1"])
def test_pair_matches_offline(pair, name):
    bag = _bag(name)
    mark = len(pair.listener.decisions)
    handed = int(estimator_status(pair).get("intra_process_handed", "0"))
    rp = pair.replay(bag, rate=10.0)
    assert_replay_ok(rp)
    seq = pair.collect(mark, bag_stamps(bag))
    ref = reference(bag, pair.est, pair.det)
    assert len(ref) == 300
    assert_same(seq, ref)
    # the intra-process handoff (the default): each estimate diagnosed once, none lost
    v = copies_done(pair, handed=handed + 300)
    assert v["intra_process"].startswith("on (/fdi/estimate to /detector"), v["intra_process"]
    assert v["intra_process_copies_lost"] == "0", v
    assert len(assert_once(pair, mark)) == 2 * 300
    # one process: both nodes report the same (process-wide) scheduling
    assert v.get("scheduling") == "normal scheduler"


def test_pair_other_publisher_still_diagnosed(pair):
    """An estimate from another publisher on fdi/estimate reaches the pair's detector (its
    copies of the local estimates are skipped by their bytes, not by the topic)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    lis = pair.listener
    with lis.cond:
        assert lis.estimates["fdi/estimate"], "no estimate recorded by the earlier tests"
        last = lis.estimates["fdi/estimate"][-1][1]
    msg = DiagnosticArray()
    msg.header.stamp.sec = last.header.stamp.sec + 5      # later: no reset in the detector
    msg.header.stamp.nanosec = last.header.stamp.nanosec
    msg.status = list(last.status)
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    skipped = int(copies_done(pair)["intra_process_copies_skipped"])
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pub = lis.node.create_publisher(DiagnosticArray, "fdi/estimate", qos)
    try:
        # the pair's detector and this listener's own estimate subscription
        lis.wait_for(lambda: pub.get_subscription_count() >= 2, 30, "the pair's detector to match")
        mark = len(lis.decisions)
        pub.publish(msg)
        got = lis.wait_for(lambda: [s for _, st, s in lis.statuses("detector: ", since=mark, source="decisions")
                                    if st == stamp and s.level != b"\x03"], 30,
                           "the diagnosis of the other publisher's estimate")
        assert {s.name for s in got} == {"detector: actuator current", "detector: position sensor"}
        want = {kv.key: kv.value for kv in last.status[0].values}
        for s in got:
            v = status_values(s)
            param = v["param"]
            assert float(v["estimate"]) == float(want[param]) or math.isnan(float(want[param]))
        # it was not taken for a local copy
        assert int(estimator_status(pair)["intra_process_copies_skipped"]) == skipped
    finally:
        lis.node.destroy_publisher(pub)
    copies_done(pair)
    assert_once(pair, mark)


def test_pair_stale_after_replay_stops(pair):
    """STALE from the detector's timer with the handoff (it saw its estimates in-process)."""
    _stale_check(pair)


def test_pair_reset_service(pair):
    """The estimator's ~/reset: the next bag matches offline through the handoff, once each."""
    mark = len(pair.listener.decisions)
    _reset_service_check(pair)
    copies_done(pair)
    assert_once(pair, mark)


@pytest.mark.parametrize("executor, intra, raw", [("lean", "true", "true"), ("single", "true", "false"),
                                                  ("lean", "false", "true")])
def test_pair_in_a_namespace(ros_env, tmp_path, executor, intra, raw):
    """Namespaced; with the lean executor (default) and rclpy's SingleThreadedExecutor with
    typed messages (raw_cdr false: the estimate's copy is recognised by rclpy's serialised
    bytes); with the intra-process handoff and without it (the estimates over DDS)."""
    p = PairPipeline(tmp_path, namespaces=("left_arm",),
                     extra_args=["-p", f"executor:={executor}", "-p", f"intra_process:={intra}",
                                 "-p", f"raw_cdr:={raw}"])
    try:
        bag = _bag("set4")
        mark = len(p.listener.decisions)
        rp = p.replay(bag, ns="left_arm", rate=10.0)
        assert_replay_ok(rp)
        assert_same(p.collect(mark, bag_stamps(bag), ns="left_arm"), reference(bag, p.est, p.det))
        if intra == "true":
            v = copies_done(p, ns="left_arm", handed=300)
            assert v["intra_process"].startswith("on (/left_arm/fdi/estimate to /left_arm/detector")
        else:
            v = estimator_status(p, "left_arm")
            assert v["intra_process"].startswith("off (intra_process false)") and \
                "intra_process_handed" not in v, v
        assert len(assert_once(p, mark, ns="left_arm")) == 2 * 300
        names = {s.name for _, _, s in p.listener.statuses()}
        assert {"left_arm/detector: actuator current", "left_arm/estimator: filter"} <= names
        assert not any(n.startswith(("detector:", "estimator:")) for n in names)
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes


def test_pair_pinned_to_one_cpu(ros_env, tmp_path):
    """cpu_affinity (the low-latency set-up at the normal scheduler, docs/NODES.md): every
    thread of the pair process on the one CPU given, the status says so, and the diagnoses
    equal the offline run's."""
    cpu = max(os.sched_getaffinity(0))
    p = PairPipeline(tmp_path, extra_args=["-p", f"cpu_affinity:=[{cpu}]"])
    try:
        bag = _bag("set4")
        mark = len(p.listener.decisions)
        rp = p.replay(bag, rate=10.0)
        assert_replay_ok(rp)
        assert_same(p.collect(mark, bag_stamps(bag)), reference(bag, p.est, p.det))
        v = copies_done(p, handed=300)
        assert v["scheduling"] == f"CPUs {cpu}", v["scheduling"]
        pid = p.procs[("", "pair")].proc.pid
        tids = os.listdir(f"/proc/{pid}/task")
        assert len(tids) > 3 and all(os.sched_getaffinity(int(t)) == {cpu} for t in tids), \
            {t: os.sched_getaffinity(int(t)) for t in tids}
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes


def test_pair_bad_input_same_as_separate_nodes(ros_env, tmp_path):
    """The bad-input bag of test_reliability_ros through the pair with the handoff: the
    estimator's exact counters as standalone, one diagnosis per accepted measurement (85),
    each once, finite."""
    from test_reliability_ros import _bad_input_bag, est_params

    bag = tmp_path / "bad_input"
    _bad_input_bag(bag)
    p = PairPipeline.__new__(PairPipeline)
    p.tmp, p.est, p.det, p._started = tmp_path, None, dict(DETECTOR), set()
    p.pfile = write_params_file(tmp_path / "p.yaml", {
        "estimator": est_params(diagnostics_period=0.05), "detector": p.det})
    from fdi_ros.nodes.harness import Listener
    p.listener = Listener(estimate_topics=["fdi/estimate"])
    p.namespaces, p.extra, p.procs = [""], [], {}
    p.start("estimator")
    try:
        p.wait_ready()
        mark = len(p.listener.decisions)
        rp = p.replay(bag, rate=1.0)
        assert_replay_ok(rp)
        want = dict(measurements=92, processed=85, rejected=5, duplicates=1, out_of_order=0,
                    future_stamps=1, time_jump_resets=1, commands_held=5, no_command=0, gaps=0,
                    # the forward jump's skipped stamps (0.69 s -> 100 s at 10 ms) are counted
                    # as missing, so sent = received + missing holds across it (docs/PAIRING.md)
                    missing_samples=9930, missing_in_jumps=9930)
        p.listener.wait_for(lambda: estimator_status(p).get("processed") == "85"
                            and estimator_status(p).get("pending") == "0", 30, "85 processed")
        v = copies_done(p, handed=85)
        assert {k: int(v[k]) for k in want} == want, v
        c = assert_once(p, mark)
        stamps = {st for st, _ in c}
        assert len(stamps) == 85 and len(c) == 2 * 85
        for _, st, s in p.listener.statuses("detector: ", since=mark, source="decisions"):
            if s.level != b"\x03":
                assert math.isfinite(float(status_values(s)["estimate"])), (st, s)
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes


def run_pair(args, timeout=60):
    r = subprocess.run([sys.executable, "-m", "fdi_ros.cli", "pair", "--ros-args", *args],
                       capture_output=True, text=True, timeout=timeout, env=dict(os.environ))
    return r.returncode, r.stdout + r.stderr


@pytest.mark.parametrize("est_change, det_change, prog, needle", [
    ({"qos_depth": 0}, {}, "estimator", "qos_depth"),
    ({"model": "quantum"}, {}, "estimator", "model"),
    ({}, {"stale_timeout": 0.0}, "detector", "stale_timeout"),
    ({}, {"position_sensor.rule": "magic"}, "detector", "position_sensor.rule"),
    ({"sched_priority": 10}, {"sched_priority": 20}, "pair", "sched_priority"),
    ({"executor": "multi"}, {}, "estimator", "executor"),
    ({"intra_process": "maybe"}, {}, "estimator", "intra_process"),
    ({}, {"intra_process": 1}, "detector", "intra_process"),
    ({}, {}, "pair", "__node"),
])
def test_pair_bad_parameter_one_line(ros_env, tmp_path, est_change, det_change, prog, needle):
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(estimator_params(), **est_change),
                                                "detector": dict(DETECTOR, **det_change)})
    extra = ["-r", "__node:=both"] if prog == "pair" and not est_change else []
    rc, out = run_pair(["--params-file", str(f), *extra])
    assert rc == 2, out
    errs = [ln for ln in out.splitlines() if "error" in ln]
    assert len(errs) == 1 and errs[0].startswith(f"{prog}: error: ") and needle in errs[0], out
    assert "Traceback" not in out, out


def test_pair_error_same_as_standalone(ros_env, tmp_path):
    """The detector section's error line is the standalone detector's, word for word."""
    f = write_params_file(tmp_path / "p.yaml", {"estimator": estimator_params(),
                                                "detector": dict(DETECTOR, stale_timeout=-2.0)})
    rc, out = run_pair(["--params-file", str(f)])
    r = subprocess.run([sys.executable, "-m", "fdi_ros.cli", "detector", "--ros-args", "--params-file",
                        str(f)], capture_output=True, text=True, timeout=60, env=dict(os.environ))
    line = [ln for ln in out.splitlines() if "error" in ln]
    alone = [ln for ln in (r.stdout + r.stderr).splitlines() if "error" in ln]
    assert rc == r.returncode == 2 and line == alone and len(line) == 1, (out, r.stderr)


def test_local_copies_matching():
    """LocalCopies (ROS-free): a copy matches the oldest expected one, a later match forgets
    the earlier ones as lost, anything else is another publisher's."""
    from fdi_ros.nodes._common import LocalCopies

    c = LocalCopies(3)
    assert not c.is_local(b"a")                       # nothing expected: another publisher
    for b in (b"a", b"b", b"c"):
        c.add(b)
    assert c.is_local(b"a") and not c.is_local(b"x") and not c.is_local(b"a")
    assert c.is_local(bytearray(b"c")) and (c.skipped, c.lost) == (2, 1) and not c.q
    for b in (b"1", b"2", b"3", b"4"):                # at most maxlen kept
        c.add(b)
    assert list(c.q) == [b"2", b"3", b"4"]


@pytest.mark.parametrize("extra", [[], ["-p", "estimator:publish_states:=false"]])
def test_pair_handoff_in_process_equals_dds_path(ros_env, tmp_path, extra):
    """The pair built in-process, both publishers recorded, set4 fed to the estimator's
    callbacks: the detector's /diagnostics from the handoff (the estimate's result, before
    the estimate is published) equal byte for byte those it publishes when the same estimate
    bytes come over DDS from another publisher; their DDS copies are skipped."""
    import rclpy

    from _inprocess import RecordingPub
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.nodes import pair as pair_mod
    from fdi_ros.nodes.adapters import RawJointState, _Header, _Stamp

    f = write_params_file(tmp_path / "p.yaml", {"estimator": estimator_params(), "detector": DETECTOR})
    argv = ["--ros-args", "--params-file", str(f), *extra]
    rclpy.init(args=["pair"] + argv)
    nodes = []
    try:
        nodes = est, det = pair_mod.build(argv)
        assert est.local is det and est.local_copies is det.copies
        order = []

        class Pub(RecordingPub):
            def __init__(self, tag):
                super().__init__()
                self.tag = tag

            def publish(self, m):
                order.append(self.tag)
                super().publish(m)
        est.pub, det.pub = Pub("estimate"), Pub("diagnostics")
        d = read_actuator_bag(_bag("set4"))

        def js(t_ns, names, pos, vel):
            return RawJointState(_Header(_Stamp(t_ns // 10**9, t_ns % 10**9), "actuator"), names, pos, vel, ())
        for k in range(len(d.t)):
            t_ns = 1_000_000_000 + k * 10_000_000
            est.on_measurement(js(t_ns, ["motor", "servo"], (math.nan, float(d.s_m[k])), (float(d.n_m[k]), math.nan)))
            est.on_command(js(t_ns, ["motor"], (), (float(d.n_ref[k]),)))
        estimates, diags = list(est.pub.got), list(det.pub.got)
        assert len(estimates) == len(diags) == 300
        assert order == ["diagnostics", "estimate"] * 300        # /diagnostics first
        for b in estimates:                                       # their DDS copies
            det._from_dds(b)
        assert len(det.pub.got) == 300 and det.copies.skipped == 300 and not det.copies.q
        det.det.reset()                                           # the same estimates from
        det.last_stamp = det.epoch_ns = None                      # another publisher
        for b in estimates:
            det._from_dds(b)
        assert det.copies.skipped == 300 and det.pub.got[300:] == diags
        first_state = (est.ekf.names[0] + ".sigma").encode()
        assert (first_state in estimates[0]) == (not extra) and b"f_a.sigma" in estimates[0]
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
