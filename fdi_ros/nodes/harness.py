"""Launch-free launcher: node subprocesses and an in-process ``/diagnostics`` listener.

The product's ``fdi monitor`` starts its nodes with it, instead of ``ros2 launch`` (not
available from pip); the integration tests and ``bench/`` reuse it. ``NodeProcess`` starts ``python -m fdi_ros.cli <node> --ros-args …`` with a copy of
``os.environ`` (the ROS wheels re-exec Python to set ``LD_LIBRARY_PATH``) and stops it with
SIGINT. ``Listener`` runs its own rclpy context and executor thread, records every
``DiagnosticArray`` on ``/diagnostics`` (``diagnostics``), on the detectors' per-decision
``fdi/status`` topics (``decisions``; ``statuses(..., source="decisions")``) and optionally on
the estimate topics, with its arrival time, and offers ``wait_for(predicate, timeout)`` on a condition variable, so callers wait
on conditions, never on fixed sleeps. ``write_params_file`` writes a ``/**/<node>`` parameter
file (applies in every namespace).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml


def write_params_file(path, sections: dict) -> Path:
    """``sections``: {node name: flat or nested params} → a ``/**/<node>`` ROS parameter file."""
    from ..estimation.config import _unflatten

    doc = {}
    for node, params in sections.items():
        nested = _unflatten(dict(params))
        key = node if node.startswith("/") else "/**/" + node
        doc[key] = {"ros__parameters": nested}
    path = Path(path)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class NodeProcess:
    """One node as a subprocess (``fdi <node> --ros-args …``), output to a log file."""

    def __init__(self, node: str, ros_args=(), env=None, log_dir=None, name=None):
        self.node = node
        self.name = name or node
        env = dict(os.environ if env is None else env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
        self.log_path = Path(log_dir or ".") / f"{self.name}.{os.getpid()}.{id(self)}.log"
        self._log = open(self.log_path, "w+")
        cmd = self.command(node)
        ros_args = list(ros_args)
        if ros_args:
            cmd += ["--ros-args"] + ros_args
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def command(self, node: str) -> list:
        """The command line before ``--ros-args`` (a subclass may wrap the interpreter)."""
        return [sys.executable, "-m", "fdi_ros.cli", node]

    def poll(self):
        return self.proc.poll()

    def wait(self, timeout=None):
        return self.proc.wait(timeout)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def stop(self, timeout: float = 10.0):
        """SIGINT, then SIGKILL if it does not exit in ``timeout``; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.flush()
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        self._log.close()


class Listener:
    """In-process subscriber recording ``/diagnostics`` (and optionally estimates)."""

    def __init__(self, domain_id: int | None = None, diagnostics_topic: str = "/diagnostics",
                 estimate_topics=(), depth: int = 10000, name: str = "fdi_listener",
                 status_topics=("fdi/status",)):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.ctx = Context()
        kw = {} if domain_id is None else {"domain_id": int(domain_id)}
        rclpy.init(context=self.ctx, **kw)
        self.node = Node(name, context=self.ctx)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.cond = threading.Condition()
        self.diagnostics = []      # (arrival monotonic, DiagnosticArray)
        self.estimates = {}        # topic -> [(arrival, DiagnosticArray)]
        self.diag_sub = self.node.create_subscription(
            DiagnosticArray, diagnostics_topic, lambda m: self._add(self.diagnostics, m), qos)
        self.decisions = []        # (arrival, DiagnosticArray) of every status topic
        self.status_subs = {t: self.node.create_subscription(
            DiagnosticArray, t, lambda m: self._add(self.decisions, m), qos) for t in status_topics}
        self.est_subs = {}
        for t in estimate_topics:
            self.estimates[t] = []
            self.est_subs[t] = self.node.create_subscription(
                DiagnosticArray, t, lambda m, t=t: self._add(self.estimates[t], m), qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop and self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop or not self.ctx.ok():
                    return
                raise

    def _add(self, lst, msg):
        with self.cond:
            lst.append((time.monotonic(), msg))
            self.cond.notify_all()

    def wait_for(self, predicate, timeout: float, what: str = "condition"):
        """Wait until ``predicate()`` is true (evaluated under the lock at every message and
        every 0.1 s); raise ``TimeoutError`` naming ``what`` otherwise."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                v = predicate()
                if v:
                    return v
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
                self.cond.wait(min(left, 0.1))

    def statuses(self, prefix: str | None = None, since: int = 0, source: str = "diagnostics"):
        """[(arrival, stamp_ns, DiagnosticStatus)] of /diagnostics (``source="decisions"``:
        of the status topics, every decision), optionally by name prefix."""
        from ._common import stamp_ns

        with self.cond:
            items = list(getattr(self, source)[since:])
        out = []
        for arr_t, m in items:
            st = stamp_ns(m.header.stamp)
            for s in m.status:
                if prefix is None or s.name.startswith(prefix):
                    out.append((arr_t, st, s))
        return out

    def close(self):
        import rclpy

        self._stop = True
        self.thread.join(5)
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.ctx)


def status_values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}
