"""pytest fixtures for the ROS tests: an isolated DDS domain per test (or per module).

``claim_domain()`` picks a ``ROS_DOMAIN_ID`` in 1..101 starting from a pid-derived offset
and holds an exclusive ``flock`` on ``/tmp/fdi_ros_domain_<id>.lock`` while it is in use, so
concurrent pytest runs on one machine (other engineers, CI jobs) never share a domain. The
``ros_env`` fixture sets that id and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in
``os.environ`` (subprocesses inherit a copy) for one test; ``ros_module_env`` for a module.
Tests that need no ROS are unaffected.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

_LOCK_DIR = Path(tempfile.gettempdir())


@contextmanager
def claim_domain():
    start = (os.getpid() * 7) % 101
    for i in range(101):
        dom = 1 + (start + i) % 101
        f = open(_LOCK_DIR / f"fdi_ros_domain_{dom}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        try:
            yield dom
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..101")


@contextmanager
def _env(dom):
    mp = pytest.MonkeyPatch()
    mp.setenv("ROS_DOMAIN_ID", str(dom))
    mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    mp.delenv("ROS_LOCALHOST_ONLY", raising=False)
    mp.setenv("PYTHONUNBUFFERED", "1")
    try:
        yield dict(os.environ)
    finally:
        mp.undo()


@pytest.fixture
def ros_env():
    with claim_domain() as dom, _env(dom) as env:
        yield env


@pytest.fixture(scope="module")
def ros_module_env():
    with claim_domain() as dom, _env(dom) as env:
        yield env


def pytest_configure(config):
    config.addinivalue_line("markers", "soak: long soak test (run with FDI_SOAK=1, see docs/RELIABILITY.md)")
