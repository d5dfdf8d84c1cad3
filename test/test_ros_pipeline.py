"""Launch-free integration tests: replay → estimator → detector as separate processes.

Each module-scoped pipeline runs in its own ROS domain (conftest). The shipped bags are
replayed at 10× real time; the detector's ``/diagnostics`` are collected by an in-process
listener and compared, sample for sample (level, estimate, σ, for every measurement stamp),
with the offline reference (``fdi_ros.nodes.reference``: ParameterEKF + Detector over
``read_actuator_bag``). Also: ``use_sim_time`` with ``/clock``, STALE after the replay
stops, the reset service, an estimator restarted mid-bag, two namespaced pipelines at once.
All waits are on conditions with timeouts.
"""
from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import Listener, NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.nodes.reference import alarm_intervals, bag_stamps, offline_statuses  # noqa: E402
from fdi_ros.paramfile import bag_path, config_path, load_params  # noqa: E402

pytestmark = pytest.mark.timeout(180)

LABEL = {"actuator_current": "actuator current", "position_sensor": "position sensor"}
BAGS = ["set1", "set2", "set3", "set4", "set4_nofault"]
STALE_TIMEOUT = 1.0

# thresholds low enough that every shipped bag has WARN/ERROR transitions (a test of the
# plumbing, not of detection quality); both decision rules are exercised
DETECTOR = {
    "hardware_id": "industrial_actuator",
    "stale_timeout": STALE_TIMEOUT,
    "faults": ["actuator_current", "position_sensor"],
    "actuator_current.param": "f_a", "actuator_current.rule": "threshold",
    "actuator_current.C": 0.25,
    "position_sensor.param": "f_s", "position_sensor.rule": "cusum",
    "position_sensor.k": 0.05, "position_sensor.h": 1.0, "position_sensor.on_count": 2,
}


def estimator_params():
    return load_params(config_path("ekf_nl_seed"), "estimator")


def _bag(name):
    try:
        return bag_path(name)
    except FileNotFoundError:
        pytest.skip(f"shipped bag {name} not present (run 'fdi make-bags')")


class Pipeline:
    """estimator + detector processes (optionally namespaced) and a /diagnostics listener."""

    def __init__(self, tmp: Path, namespaces=("",), extra_args=(), listener=None):
        self.tmp = tmp
        self.est = estimator_params()
        self.det = dict(DETECTOR)
        # pairing_timeout 1 s: these tests compare with the offline run bit for bit, where every
        # measurement has its own command; a stall of the command stream longer than the
        # timeout legitimately holds the previous command (a CI run saw one 0.1 s stall right
        # after an estimator restart: "no speed command arrived for the measurement at
        # 1.63 s"). Holding itself is tested in test_reliability_ros (timeout 0.05 s).
        self.pfile = write_params_file(tmp / "params.yaml", {
            "estimator": dict(self.est, diagnostics_period=0.2, pairing_timeout=1.0),
            "detector": self.det})
        self.listener = listener or Listener(estimate_topics=[
            (ns + "/" if ns else "") + "fdi/estimate" for ns in namespaces], status_topics=[
            (ns + "/" if ns else "") + "fdi/status" for ns in namespaces])
        self.namespaces = list(namespaces)
        self.extra = list(extra_args)
        self.procs = {}
        for ns in namespaces:
            for node in ("estimator", "detector"):
                self.start(node, ns)
        self.wait_ready()

    def ns_args(self, ns):
        return ["-r", f"__ns:=/{ns}"] if ns else []

    def start(self, node, ns=""):
        p = NodeProcess(node, ["--params-file", str(self.pfile)] + self.extra + self.ns_args(ns),
                        log_dir=self.tmp, name=f"{ns or 'root'}_{node}")
        self.procs[(ns, node)] = p
        return p

    def _check_alive(self):
        for (ns, node), p in self.procs.items():
            if p.poll() is not None:
                raise AssertionError(f"{ns}/{node} exited with {p.poll()}:\n{p.output()}")

    def wait_ready(self, timeout=60.0):
        def ready():
            self._check_alive()
            if self.listener.diag_sub.get_publisher_count() < 2 * len(self.namespaces):
                return False
            for ns in self.namespaces:
                pre = (ns + "/" if ns else "") + "estimator: filter"
                if not any(int(status_values(s).get("estimate_subscribers", "0")) >= 1
                           for _, _, s in self.listener.statuses(pre)):
                    return False
                # the detector's writer must have matched our reader too (matching is
                # asymmetric: seeing a publisher does not mean it sees us); its periodic
                # STALE status before the first estimate proves it (not under sim time: its
                # clock stands still until /clock, so it says nothing before the replay)
                if "use_sim_time:=true" not in self.extra and not any(
                        True for _ in self.listener.statuses((ns + "/" if ns else "") + "detector: ",
                                                         source="decisions")):
                    return False
            return True
        self.listener.wait_for(ready, timeout, "estimator and detector to be up and matched")

    def replay(self, bag, ns="", rate=10.0, extra=()):
        # wait_for_pipeline: the estimator's readers must have matched the replay's writers
        # (matching is per side; a first command sent before that arrives only with the next
        # heartbeat, after pairing_timeout). Not under sim time: the estimator's reports are
        # stamped by a clock that stands still until the replay's /clock.
        pipeline = [] if "use_sim_time:=true" in self.extra else ["-p", "wait_for_pipeline:=true"]
        return NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={float(rate)}",
                                      "-p", "wait_for_subscribers:=1", "-p", "progress_period:=0.0",
                                      *pipeline, *extra] + self.ns_args(ns),
                           log_dir=self.tmp, name=f"{ns or 'root'}_replay_{Path(bag).name}")

    def collect(self, mark, stamps, ns="", timeout=60.0):
        """Detector results since diagnostics index ``mark`` until the last stamp arrived:
        {stamp: {fault label: (level, estimate, sigma)}} (STALE excluded)."""
        prefix = (ns + "/" if ns else "") + "detector: "
        last = stamps[-1]

        def done():
            self._check_alive()
            return any(st == last for _, st, s in self.listener.statuses(prefix, since=mark, source="decisions")
                       if s.level != b"\x03")
        self.listener.wait_for(done, timeout, f"diagnostics of the last sample ({ns or 'root'})")
        seq = {}
        for _, st, s in self.listener.statuses(prefix, since=mark, source="decisions"):
            if s.level == b"\x03":
                continue
            v = status_values(s)
            assert float(v["level"]) == s.level[0]
            seq.setdefault(st, {})[s.name[len(prefix):]] = (s.level[0], float(v["estimate"]),
                                                             float(v["sigma"]))
        return seq

    def close(self):
        codes = {k: p.stop() for k, p in self.procs.items()}
        self.listener.close()
        return codes


def assert_replay_ok(rp, timeout=60):
    rc = rp.wait(timeout)
    assert rc == 0, f"replay exit code {rc}:\n{rp.output()}"


def reference(bag, est, det, start_index=0, epoch_index=None):
    ref = offline_statuses(bag, est, det, start_index=start_index, epoch_index=epoch_index)
    return {st: {LABEL[f]: v for f, v in d.items()} for st, d in ref}


def assert_same(seq, ref, exact=True):
    assert sorted(seq) == sorted(ref), (
        f"stamps differ: {len(seq)} diagnosed vs {len(ref)} offline; missing "
        f"{sorted(set(ref) - set(seq))[:5]}, extra {sorted(set(seq) - set(ref))[:5]}")
    for st in sorted(ref):
        for label, (lv, m, s) in ref[st].items():
            got = seq[st][label]
            assert got[0] == lv, f"{label} at {st / 1e9:.2f} s: level {got[0]} != offline {lv}"
            if exact:
                assert (got[1], got[2]) == (m, s) or (math.isnan(m) and math.isnan(got[1])), \
                    f"{label} at {st / 1e9:.2f} s: {got[1:]} != offline {(m, s)}"
            else:
                assert got[1] == pytest.approx(m, rel=1e-6, abs=1e-9)


@pytest.fixture(scope="module")
def pipe(ros_module_env, tmp_path_factory):
    p = Pipeline(tmp_path_factory.mktemp("pipe"))
    yield p
    codes = p.close()
    assert all(c == 0 for c in codes.values()), f"nodes did not exit cleanly on SIGINT: {codes}"


@pytest.mark.parametrize("name", BAGS)
def test_replay_matches_offline(pipe, name):
    bag = _bag(name)
    stamps = bag_stamps(bag)
    mark = len(pipe.listener.decisions)
    t0 = time.monotonic()
    rp = pipe.replay(bag, rate=10.0)
    assert_replay_ok(rp)
    seq = pipe.collect(mark, stamps)
    wall = time.monotonic() - t0
    out = rp.output()
    m = re.search(r"\(([\d.]+)x real time\)", out)
    # requested 10x; the achieved rate is measured (a CPU-starved replay publishes late
    # messages at once, so under heavy load it comes out lower: 4.x seen at load 12-17);
    # what this test checks is the sameness below, the rate only that replay ran fast
    assert m and float(m.group(1)) >= 2.0, out
    ref = reference(bag, pipe.est, pipe.det)
    assert len(ref) == len(stamps) == 300
    try:
        assert_same(seq, ref)
    except AssertionError:
        st = pipe.listener.statuses("estimator: filter")
        print("estimator status:", status_values(st[-1][2]) if st else None)
        raise
    print(f"{name}: {len(seq)} samples identical to offline; replay {m.group(1)}x, "
          f"{wall:.2f} s until the last diagnostic; alarms {alarm_intervals(sorted(seq.items()))}")


def test_thresholds_give_transitions(pipe):
    """The comparison above is only meaningful if the reference has alarms to compare."""
    n_err = 0
    for name in ("set3", "set4"):
        ref = reference(_bag(name), pipe.est, pipe.det)
        iv = alarm_intervals(sorted((st, {k: v[0] for k, v in d.items()}) for st, d in ref.items()))
        n_err += sum(len(v) for v in iv.values())
    assert n_err >= 2


def test_stale_after_replay_stops(pipe):
    bag = _bag("set4")
    stamps = bag_stamps(bag)
    mark = len(pipe.listener.decisions)
    rp = pipe.replay(bag, rate=10.0)
    assert_replay_ok(rp)
    pipe.collect(mark, stamps)
    prefix = "detector: "

    last_ok = max(a for a, st, s in pipe.listener.statuses(prefix, since=mark, source="decisions") if s.level != b"\x03")

    def stale_seen():
        return [a for a, st, s in pipe.listener.statuses(prefix, since=mark, source="decisions")
                if s.level == b"\x03" and a > last_ok]
    pipe.listener.wait_for(stale_seen, STALE_TIMEOUT + 5, "STALE")
    first_stale = min(stale_seen())
    delay = first_stale - last_ok
    print(f"STALE {delay:.3f} s after the last estimate (stale_timeout {STALE_TIMEOUT} s)")
    s = [s for a, st, s in pipe.listener.statuses(prefix, since=mark, source="decisions")
         if s.level == b"\x03" and a > last_ok][0]
    v = status_values(s)
    assert v["level"] == "3" and "no estimate" in s.message and s.hardware_id == "industrial_actuator"
    # never before the timeout, by the detector's own clock (its message gives the age, to
    # 0.1 s). Seen from this listener the gap also holds the delivery skew of the last
    # decisions and the STALE: under load the last decisions of a 10x burst arrive late
    # (0.88 s seen in CI, and a gap of only 0.51 s once), so the listener's gap bounds only
    # how late the STALE comes: the timeout plus the check period and scheduling delay
    # (1.03-1.09 s on a quiet machine, 1.42 s seen at load 12-17 on 2 cores)
    m = re.search(r"no estimate received for ([\d.]+) s", s.message)
    assert m and float(m.group(1)) >= STALE_TIMEOUT - 0.05, s.message
    assert delay <= STALE_TIMEOUT + 0.75


def test_reset_service(pipe):
    from std_srvs.srv import Trigger

    cli = pipe.listener.node.create_client(Trigger, "/estimator/reset")
    assert cli.wait_for_service(timeout_sec=20)
    fut = cli.call_async(Trigger.Request())
    pipe.listener.wait_for(fut.done, 20, "the reset service response")
    assert fut.result().success
    pipe.listener.wait_for(
        lambda: any(status_values(s).get("service_resets") == "1"
                    for _, _, s in pipe.listener.statuses("estimator: filter")),
        10, "service_resets = 1 in the estimator status")
    # after a reset the filter restarts cleanly: the next bag still matches offline
    bag = _bag("set2")
    mark = len(pipe.listener.decisions)
    rp = pipe.replay(bag, rate=10.0)
    assert_replay_ok(rp)
    assert_same(pipe.collect(mark, bag_stamps(bag)), reference(bag, pipe.est, pipe.det))


def test_estimator_restart_mid_bag_recovers(pipe):
    bag = _bag("set4")
    stamps = bag_stamps(bag)
    mark = len(pipe.listener.decisions)
    rp = pipe.replay(bag, rate=0.4)         # 7.5 s of replay: time to restart
    t_kill = stamps[0] + 500_000_000

    def reached():
        return any(st >= t_kill for _, st, s in pipe.listener.statuses("detector: ", since=mark, source="decisions")
                   if s.level != b"\x03")
    pipe.listener.wait_for(reached, 60, "0.5 s of bag time diagnosed")
    old = pipe.procs[("", "estimator")]
    assert old.stop() == 0, old.output()
    mark2 = len(pipe.listener.decisions)
    n_est = len(pipe.listener.estimates["fdi/estimate"])
    pipe.start("estimator")
    assert_replay_ok(rp)
    seq = pipe.collect(mark2, stamps)
    assert seq, "no diagnostics after the restart"
    # the new filter run: its time origin (epoch_ns) from the estimates the detector saw
    est_msgs = [m for _, m in pipe.listener.estimates["fdi/estimate"][n_est:]]
    vals = [status_values(m.status[0]) for m in est_msgs]
    epochs = {int(v["epoch_ns"]) for v in vals}
    assert len(epochs) == 1, epochs
    e0 = stamps.index(epochs.pop())
    first = min(seq)
    k0 = stamps.index(first)
    print(f"estimator restarted; new filter from sample {e0} ({(stamps[e0] - stamps[0]) / 1e9:.2f} s), "
          f"first diagnosed sample {k0}, {len(seq)} samples after it")
    assert 30 <= k0 < 295
    # the restarted filter equals an offline run started at the first sample it processed
    # (found by matching the estimates: messages published before the new estimator's
    # publisher matched the detector are lost); the detector restarts with the new run
    for start in range(e0, k0 + 1):
        ref = reference(bag, pipe.est, pipe.det, start_index=start, epoch_index=e0)
        if first in ref and all(seq[first][lb][1:] == ref[first][lb][1:] for lb in ref[first]):
            break
    else:
        raise AssertionError(f"no offline start in {e0}..{k0} reproduces the estimates after the restart")
    print(f"offline run from sample {start} reproduces it ({'no' if start == k0 else k0 - start} "
          f"estimates lost before the detector matched)")
    ref = {st: v for st, v in ref.items() if st >= first}
    for st in ref:       # estimates bit for bit from the first diagnosed sample on
        for lb, (lv, m, sg) in ref[st].items():
            assert seq[st][lb][1:] == (m, sg), (st, lb)
    if start == k0:      # no estimate lost: the decisions too, sample for sample
        assert_same(seq, ref)
    else:                # decisions of the stateless threshold rule, once the restarted
        # detector's warmup (0.1 s from the first estimate it saw) is over: the offline run
        # started `k0 - start` samples earlier, so its warmup ended earlier (one sample of
        # margin: the warmup compares float seconds, 0.1 s may end a sample later)
        warm_end = first + 110_000_000
        for st in ref:
            if st >= warm_end:
                assert seq[st]["actuator current"][0] == ref[st]["actuator current"][0], st


def test_use_sim_time_same_result(ros_env, tmp_path):
    p = Pipeline(tmp_path, extra_args=["-p", "use_sim_time:=true"])
    try:
        for name in ("set3", "set4"):
            bag = _bag(name)
            mark = len(p.listener.decisions)
            rp = p.replay(bag, rate=10.0, extra=["-p", "publish_clock:=true"])
            assert_replay_ok(rp)
            seq = p.collect(mark, bag_stamps(bag))
            assert_same(seq, reference(bag, p.est, p.det))
        # the estimator's status is stamped with the node clock = bag time
        st = [st for _, st, s in p.listener.statuses("estimator: filter")]
        assert st and max(st) <= bag_stamps(bag)[-1] + 10**9
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes


def test_two_namespaces_at_once(ros_env, tmp_path):
    p = Pipeline(tmp_path, namespaces=("left_arm", "right_arm"))
    try:
        bags = {"left_arm": _bag("set4"), "right_arm": _bag("set3")}
        mark = len(p.listener.decisions)
        reps = {ns: p.replay(b, ns=ns, rate=10.0) for ns, b in bags.items()}
        for ns, rp in reps.items():
            assert_replay_ok(rp)
        for ns, b in bags.items():
            seq = p.collect(mark, bag_stamps(b), ns=ns)
            assert_same(seq, reference(b, p.est, p.det))
        names = {s.name for _, _, s in p.listener.statuses()}
        assert {"left_arm/detector: actuator current", "right_arm/detector: position sensor",
                "left_arm/estimator: filter", "right_arm/estimator: filter"} <= names
        assert not any(n.startswith("detector:") for n in names)
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes


def assert_published_thresholds(lis, mark, bag, est, det):
    """The ``threshold`` KeyValue of every detector status is where the alarm starts on the
    estimate's own scale, as offline: b + C for ``load_baseline`` (the baseline frozen
    during a load), C·σ for ``threshold``."""
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.evaluation.runner import run
    from fdi_ros.nodes.detector import build_detector
    from fdi_ros.nodes.estimator import build_config

    data = read_actuator_bag(bag)
    d, _ = build_detector(dict(det))
    rr = run(data, build_config(dict(est)), d.rules)
    stamps = data.t0_ns + np.round(data.t * 1e9).astype(np.int64)
    want = {}
    for r in d.rules:
        if r.rule == "load_baseline":
            b = rr.bound[r.fault]
        else:
            b = rr.threshold[r.fault] * rr.series(r.param)[1]
        for k in range(len(rr.t)):
            want[(int(stamps[k]), LABEL[r.fault])] = float(b[k])
    got = {}
    for _, st, s in lis.statuses("detector: ", since=mark, source="decisions"):
        if s.level != b"\x03":
            got[(st, s.name[len("detector: "):])] = float(status_values(s)["threshold"])
    assert sorted(got) == sorted(want)
    bad = [(k, got[k], want[k]) for k in sorted(want) if got[k] != want[k]]
    assert not bad, f"{len(bad)} published thresholds differ from offline, first {bad[:3]}"
    rules = {r.fault: r.rule for r in d.rules}
    if rules.get("actuator_current") == "load_baseline":
        cur = [v for (st, lab), v in sorted(want.items()) if lab == LABEL["actuator_current"]]
        C = next(r.C for r in d.rules if r.fault == "actuator_current")
        # b + C, not C: the published level moves with the baseline
        assert len(set(cur)) > 1 and any(abs(v - C) > 0.05 for v in cur), cur[:5]


def test_shipped_presets_match_fdi_eval(ros_env, tmp_path):
    """The shipped tuning (ekf_nl.yaml + the calibrated detector_ekf_nl.yaml), as users run it."""
    try:
        est = load_params(config_path("ekf_nl"), "estimator")
        det = load_params(config_path("detector_ekf_nl"), "detector")
    except FileNotFoundError as e:
        pytest.skip(str(e))
    lis = Listener()
    pfile = write_params_file(tmp_path / "shipped.yaml", {
        "estimator": dict(est, diagnostics_period=0.2), "detector": det})
    p = Pipeline.__new__(Pipeline)
    p.tmp, p.est, p.det, p.pfile, p.listener = tmp_path, est, det, pfile, lis
    p.namespaces, p.extra, p.procs = [""], [], {}
    for node in ("estimator", "detector"):
        p.start(node)
    try:
        p.wait_ready()
        for name in ("set4", "set3"):
            bag = _bag(name)
            mark = len(lis.decisions)
            rp = p.replay(bag, rate=10.0)
            assert_replay_ok(rp)
            seq = p.collect(mark, bag_stamps(bag))
            ref = reference(bag, est, det)
            assert_same(seq, ref)
            assert_published_thresholds(lis, mark, bag, est, det)
            print(f"shipped presets, {name}: alarms {alarm_intervals(sorted(seq.items()))}")
    finally:
        codes = p.close()
    assert all(c == 0 for c in codes.values()), codes
