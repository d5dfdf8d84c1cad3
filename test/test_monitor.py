"""README's main job, ``fdi monitor``, as a user runs it: the three nodes on a shipped bag,
the live level changes, the summary against the true fault windows and the offline check;
and a missing bag as a one-line error."""
from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.timeout(180)


def _monitor(args, env):
    return subprocess.run([sys.executable, "-m", "fdi_ros.cli", "monitor", *args], env=env,
                          capture_output=True, text=True, timeout=170)


def test_monitor_shipped_bag(ros_env):
    p = _monitor(["set3", "--rate", "10"], ros_env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "summary (300/300 samples diagnosed" in p.stdout, p.stdout
    assert "position sensor  alarms: 0.77-0.91 s; true fault 0.70-0.90 s" in p.stdout, p.stdout
    assert "offline reference: identical, sample for sample" in p.stdout, p.stdout


def test_monitor_missing_bag_is_one_line(ros_env):
    p = _monitor(["no_such_bag"], ros_env)
    assert p.returncode == 1 and p.stderr.strip() == "fdi monitor: error: bag no_such_bag does not exist"
