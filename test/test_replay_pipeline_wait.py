"""Launch-free test of ``replay -p wait_for_pipeline:=true``: estimator, detector and replay
started at the same moment, the replay fast (10×). The replay holds its first message until
the estimator reports a consumer of its estimates, so the detector diagnoses every sample of
the bag exactly as offline; with no detector at all the replay gives up after
``wait_timeout`` with a one-line error naming what it waited for (exit 3)."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from test_ros_pipeline import DETECTOR, LABEL, _bag, assert_same, estimator_params  # noqa: E402

from fdi_ros.nodes.harness import Listener, NodeProcess, write_params_file  # noqa: E402
from fdi_ros.nodes.reference import bag_stamps, offline_statuses  # noqa: E402

pytestmark = pytest.mark.timeout(240)


def _collect(lis, stamps, timeout=90.0):
    last = stamps[-1]

    def done():
        return any(st == last for _, st, s in lis.statuses("detector: ", source="decisions")
                   if s.level != b"\x03")
    lis.wait_for(done, timeout, "the detector's diagnosis of the bag's last sample")
    seq = {}
    for _, st, s in lis.statuses("detector: ", source="decisions"):
        if s.level == b"\x03":
            continue
        v = {kv.key: kv.value for kv in s.values}
        seq.setdefault(st, {})[s.name[len("detector: "):]] = (s.level[0], float(v["estimate"]),
                                                             float(v["sigma"]))
    return seq


def test_replay_waits_for_the_whole_pipeline(ros_env, tmp_path):
    bag = _bag("set3")
    est, det = estimator_params(), dict(DETECTOR)
    pfile = write_params_file(tmp_path / "params.yaml", {
        "estimator": dict(est, diagnostics_period=0.2, pairing_timeout=1.0), "detector": det})
    lis = Listener(estimate_topics=["fdi/estimate"], status_topics=["fdi/status"])
    procs = [NodeProcess(n, ["--params-file", str(pfile)], log_dir=tmp_path, name=n)
             for n in ("estimator", "detector")]
    # the test's own listener must hear the detector first (its periodic STALE before any
    # estimate); that link is the test's, not the pipeline's: estimator → detector is left
    # to the replay's wait
    lis.wait_for(lambda: any(True for _ in lis.statuses("detector: ", source="decisions")), 60,
                 "the detector's first status")
    rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", "rate:=10.0", "-p", "wait_for_subscribers:=1",
                                "-p", "wait_for_pipeline:=true", "-p", "progress_period:=0.0"],
                     log_dir=tmp_path, name="replay")
    try:
        rc = rp.wait(120)
        assert rc == 0, rp.output()
        assert "waiting until an estimator reports a consumer" in rp.output()
        stamps = bag_stamps(bag)
        seq = _collect(lis, stamps)
        ref = {st: {LABEL[f]: v for f, v in d.items()} for st, d in offline_statuses(bag, est, det)}
        assert len(ref) == 300
        assert_same(seq, ref)
    finally:
        for p in procs:
            p.stop()
        lis.close()


def test_replay_pipeline_wait_times_out_without_a_detector(ros_env, tmp_path):
    pfile = write_params_file(tmp_path / "params.yaml", {"estimator": dict(estimator_params())})
    est = NodeProcess("estimator", ["--params-file", str(pfile)], log_dir=tmp_path, name="estimator")
    rp = NodeProcess("replay", ["-p", f"bag:={_bag('set3')}", "-p", "wait_for_subscribers:=1",
                                "-p", "wait_for_pipeline:=true", "-p", "wait_timeout:=4.0",
                                "-p", "progress_period:=0.0"], log_dir=tmp_path, name="replay")
    try:
        rc = rp.wait(120)
        out = rp.output()
        assert rc == 3, out
        assert "timed out after 4 s waiting for an estimator to report a consumer" in out, out
        assert "Traceback" not in out
    finally:
        est.stop()
