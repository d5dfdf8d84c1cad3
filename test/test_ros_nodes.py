"""Node-level ROS tests: start-up errors, replay failures, estimator input handling, packaging.

Wrong parameter files and bad bags must give a one-line message naming the problem and a
non-zero exit, never a traceback. The estimator is fed a hand-made bag with a repeated
stamp, an out-of-order stamp, a NaN and a wrongly sized measurement, a loop (time jump
back) and measurements whose commands never come; its ``/diagnostics`` counters and the
number of published estimates must say exactly that. The packaging test installs the
package into a temporary prefix the way colcon's ament_python build does (``setup.py
install --prefix`` from a copy of the source) and runs an executable from ``lib/fdi_ros``.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import Listener, NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.paramfile import config_path, load_params  # noqa: E402

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parent.parent


def run_node(node, args, timeout=60):
    r = subprocess.run([sys.executable, "-m", "fdi_ros.cli", node, "--ros-args", *args],
                       capture_output=True, text=True, timeout=timeout, env=dict(os.environ))
    return r.returncode, r.stdout + r.stderr


def good_estimator():
    return load_params(config_path("ekf_nl_seed"), "estimator")


DETECTOR = {"faults": ["actuator_current", "position_sensor"],
            "actuator_current.C": 3.0, "position_sensor.C": 3.0}


@pytest.mark.parametrize("change, needle", [
    ({"Q1": [1.0, 2.0]}, "Q1"),
    ({"substeps": 0}, "substeps"),
    ({"model": "quantum"}, "model"),
    ({"Q3": 1.0}, "Q3"),
    ({"pairing_timeout": -1.0}, "pairing_timeout"),
    ({"sched_priority": 200}, "sched_priority"),
    ({"cpu_affinity": [4096]}, "cpu_affinity"),
    ({"executor": "multi"}, "executor"),
])
def test_estimator_bad_parameter_names_it(ros_env, tmp_path, change, needle):
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(good_estimator(), **change)})
    rc, out = run_node("estimator", ["--params-file", str(f)])
    assert rc == 2, out
    assert needle in out and "Traceback" not in out, out
    assert len([ln for ln in out.splitlines() if "error" in ln]) == 1, out


@pytest.mark.parametrize("change, needle", [
    ({"actuator_current.C": None}, "actuator_current.C"),
    ({"position_sensor.rule": "magic"}, "position_sensor.rule"),
    ({"stale_timeout": 0.0}, "stale_timeout"),
    ({"actuator_current.bogus": 1}, "bogus"),
    ({"sched_priority": -1}, "sched_priority"),
])
def test_detector_bad_parameter_names_it(ros_env, tmp_path, change, needle):
    p = dict(DETECTOR)
    for k, v in change.items():
        if v is None:
            p.pop(k)
        else:
            p[k] = v
    f = write_params_file(tmp_path / "d.yaml", {"detector": p})
    rc, out = run_node("detector", ["--params-file", str(f)])
    assert rc == 2, out
    assert needle in out and "Traceback" not in out, out


def test_unparsable_params_file(ros_env, tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("estimator:\n  ros__parameters:\n    Q1: [1, 2.0, x\n")
    rc, out = run_node("estimator", ["--params-file", str(f)])
    assert rc == 2 and "Traceback" not in out, out


def _custom_type_bag(path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg("float64 x\n", "acme_msgs/msg/Thing"))
    Thing = ts.types["acme_msgs/msg/Thing"]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/acme/thing", "acme_msgs/msg/Thing", typestore=ts)
        w.write(c, 1, ts.serialize_cdr(Thing(x=1.0), "acme_msgs/msg/Thing"))


def test_replay_errors_are_one_line(ros_env, tmp_path):
    rc, out = run_node("replay", ["-p", f"bag:={tmp_path / 'missing'}"])
    assert rc == 2 and "does not exist" in out and "Traceback" not in out, out
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    (bad / "metadata.yaml").write_text("not: a rosbag2 metadata\n")
    rc, out = run_node("replay", ["-p", f"bag:={bad}"])
    assert rc == 2 and "cannot open bag" in out and "Traceback" not in out, out
    _custom_type_bag(tmp_path / "custom")
    rc, out = run_node("replay", ["-p", f"bag:={tmp_path / 'custom'}"])
    assert rc == 2 and "acme_msgs/msg/Thing" in out and "Traceback" not in out, out
    rc, out = run_node("replay", ["-p", "bag:=set4", "-p", "rate:=-2.0"])
    assert rc == 2 and "'rate'" in out, out
    rc, out = run_node("replay", ["-p", "bag:=set4", "-p", "sched_priority:=100"])
    assert rc == 2 and "'sched_priority'" in out and "Traceback" not in out, out


def test_sched_priority_applied_or_warned(ros_env, tmp_path):
    """sched_priority: every thread SCHED_FIFO where permitted (root, CAP_SYS_NICE), else a
    warning and the normal scheduler; the status value ``scheduling`` says which."""
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(good_estimator(), diagnostics_period=0.2)})
    lis = Listener()
    try:
        with NodeProcess("estimator", ["--params-file", str(f), "-p", "sched_priority:=1"],
                         log_dir=tmp_path) as est:
            got = lis.wait_for(lambda: [status_values(s) for _, _, s in lis.statuses("estimator: filter")],
                               60, "the estimator's status")
            sched = got[-1]["scheduling"]
            if sched.startswith("SCHED_FIFO"):
                tids = os.listdir(f"/proc/{est.proc.pid}/task")
                assert tids and all(os.sched_getscheduler(int(t)) == os.SCHED_FIFO for t in tids), sched
            else:
                assert sched.startswith("normal scheduler (SCHED_FIFO refused)"), sched
                assert "sched_priority 1 not applied" in est.output()
    finally:
        lis.close()


def _irregular_bag(path):
    """Measurements 0..39 with a repeat of 10, an out-of-order stamp after 20, a NaN at 30
    and a wrongly sized message at 31; then a loop back to 0..9; then 10..14 without commands."""
    from fdi_ros.bagio.actuator_bag import JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore, joint_state
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    nan = float("nan")
    rng = np.random.default_rng(1)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        cc = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        t_bag = [0]

        def put(conn, stamp_ms, msg):
            t_bag[0] += 1_000_000     # bag time increases: the replay keeps this order
            w.write(conn, t_bag[0], ts.serialize_cdr(msg, JS_TYPE))

        def meas(k, vel=None, names=("motor", "servo")):
            ns = k * 10_000_000
            v = [rng.normal(0, 0.3), nan] if vel is None else vel
            return joint_state(ts, ns, "actuator", names, [nan, rng.normal(0, 0.002)][:len(names)], v)

        def cmd(k):
            return joint_state(ts, k * 10_000_000, "actuator", ["motor"], [], [0.0])

        for k in range(40):
            if k == 30:
                m = meas(k, vel=[nan, nan])
            elif k == 31:
                m = joint_state(ts, k * 10_000_000, "actuator", ["motor", "servo"], [nan], [0.1, nan])
            else:
                m = meas(k)
            put(cm, k, m)
            put(cc, k, cmd(k))
            if k == 10:
                put(cm, k, meas(k))                                   # repeated stamp
            if k == 20:
                m = joint_state(ts, 195_000_000, "actuator", ["motor", "servo"], [nan, 0.0], [0.0, nan])
                put(cm, k, m)                                         # out of order (0.195 s)
        for k in range(10):                                           # loop: back to t = 0
            put(cm, k, meas(k))
            put(cc, k, cmd(k))
        for k in range(10, 15):                                       # commands stop
            put(cm, k, meas(k))


def test_estimator_input_handling(ros_env, tmp_path):
    bag = tmp_path / "irregular"
    _irregular_bag(bag)
    # pairing_timeout 1 s: the counts below are exact, so a command-stream stall longer than
    # the default 0.1 s on a busy machine (one more measurement held) must not enter them;
    # one CI dry run timed out here waiting for commands_held == 5
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(good_estimator(), diagnostics_period=0.2,
                                                                   time_jump_threshold=0.1,
                                                                   pairing_timeout=1.0)})
    lis = Listener(estimate_topics=["fdi/estimate"])
    est = NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path)
    try:
        def latest():
            st = lis.statuses("estimator: filter")
            if est.poll() is not None:
                raise AssertionError(est.output())
            return status_values(st[-1][2]) if st else None
        lis.wait_for(lambda: latest() and latest()["estimate_subscribers"] == "1", 60, "estimator up")
        rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", "rate:=1.0", "-p", "wait_for_subscribers:=1"],
                         log_dir=tmp_path)
        assert rp.wait(60) == 0, rp.output()
        lis.wait_for(lambda: latest()["commands_held"] == "5" and latest()["pending"] == "0", 30,
                     "the held measurements")
        v = latest()
        counts = {k: int(v[k]) for k in ("measurements", "processed", "rejected", "out_of_order",
                                          "duplicates", "time_jump_resets", "commands_held", "no_command")}
        assert counts == dict(measurements=57, processed=53, rejected=2, out_of_order=1, duplicates=1,
                              time_jump_resets=1, commands_held=5, no_command=0), (counts, est.output())
        n_est = len(lis.estimates["fdi/estimate"])
        assert n_est == 53
        resets = [m for _, m in lis.estimates["fdi/estimate"]
                  if status_values(m.status[0])["reset"] == "1"]
        assert len(resets) == 2          # start and the loop
        out = est.output()
        assert "time jumped back" in out and "holding" in out and "rejected" in out
    finally:
        assert est.stop() == 0
        lis.close()


def test_colcon_style_install(ros_env, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("setup.py", "setup.cfg", "package.xml"):
        shutil.copy(ROOT / name, src / name)
    for d in ("resource", "config", "fdi_ros"):
        shutil.copytree(ROOT / d, src / d, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    prefix = tmp_path / "install"
    r = subprocess.run([sys.executable, "setup.py", "-q", "build", "--build-base", str(tmp_path / "build"),
                        "install", "--prefix", str(prefix), "--single-version-externally-managed",
                        "--record", str(tmp_path / "record.txt")],
                       cwd=src, capture_output=True, text=True, env=dict(os.environ), timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    for exe in ("replay", "estimator", "detector", "pair"):
        p = prefix / "lib" / "fdi_ros" / exe
        assert p.is_file() and os.access(p, os.X_OK), sorted(os.listdir(prefix / "lib"))
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "fdi_ros").is_file()
    assert (prefix / "share" / "fdi_ros" / "package.xml").is_file()
    cfgs = {p.name for p in (prefix / "share" / "fdi_ros" / "config").glob("*.yaml")}
    assert {"replay.yaml", "ekf_nl_seed.yaml"} <= cfgs
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    r = subprocess.run([str(prefix / "lib" / "fdi_ros" / "replay"), "--ros-args", "-p",
                        f"bag:={tmp_path / 'no_such_bag'}"], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr, r.stderr
    # the package and its nodes are installed; configs are found through the ament prefix
    # (in this venv the editable install's import hook wins over PYTHONPATH, so which copy
    # is imported is not checked here)
    assert (site / "fdi_ros" / "nodes" / "replay.py").is_file()
    r = subprocess.run([sys.executable, "-c", "import fdi_ros.paramfile as p; print(p.config_path('replay'))"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.stdout.strip() == str(prefix / "share" / "fdi_ros" / "config" / "replay.yaml"), r.stdout + r.stderr
