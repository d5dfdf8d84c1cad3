"""The composed pair (``fdi pair``: estimator + detector nodes in one process, one executor).

Reuses the harness of test_ros_pipeline: the pair on shipped bags at 10× gives the offline
run's /diagnostics levels and estimates bit for bit, in the root namespace and moved by
``-r __ns:=``; a bad parameter in either section gives the standalone node's one-line error
and exit code 2 (no hang); scheduling parameters that disagree between the sections are
refused. Each test runs in its own ROS domain (conftest); waits are on conditions.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.nodes.reference import bag_stamps  # noqa: E402
from test_ros_pipeline import (DETECTOR, Pipeline, _bag, assert_replay_ok, assert_same,  # noqa: E402
                               estimator_params, reference)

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


@pytest.mark.parametrize("name", ["set4", "set3", "set1"])
def test_pair_matches_offline(pair, name):
    bag = _bag(name)
    mark = len(pair.listener.diagnostics)
    rp = pair.replay(bag, rate=10.0)
    assert_replay_ok(rp)
    seq = pair.collect(mark, bag_stamps(bag))
    ref = reference(bag, pair.est, pair.det)
    assert len(ref) == 300
    assert_same(seq, ref)
    # one process: both nodes report the same (process-wide) scheduling
    st = pair.listener.statuses("estimator: filter")
    assert st and status_values(st[-1][2]).get("scheduling") == "normal scheduler"


@pytest.mark.parametrize("executor", ["lean", "single"])
def test_pair_in_a_namespace(ros_env, tmp_path, executor):
    """Namespaced; with the lean executor (default) and rclpy's SingleThreadedExecutor."""
    p = PairPipeline(tmp_path, namespaces=("left_arm",), extra_args=["-p", f"executor:={executor}"])
    try:
        bag = _bag("set4")
        mark = len(p.listener.diagnostics)
        rp = p.replay(bag, ns="left_arm", rate=10.0)
        assert_replay_ok(rp)
        assert_same(p.collect(mark, bag_stamps(bag), ns="left_arm"), reference(bag, p.est, p.det))
        names = {s.name for _, _, s in p.listener.statuses(since=mark)}
        assert {"left_arm/detector: actuator current", "left_arm/estimator: filter"} <= names
        assert not any(n.startswith(("detector:", "estimator:")) for n in names)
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
