"""Benchmark: CPU per actuator-sample of the ``fleet`` node at N actuators, beside the pair.

For each N (default 1, 8, 32, 100) the fleet node runs as a subprocess monitoring N
actuators from one JointState with 2N joints (motor/servo per actuator) and one command
JointState with N joints; this process publishes K samples (the shipped bag set4_nofault's
measurements and commands, cycled; stamps 10 ms apart), paced at ``--rate`` (1000 Hz) but
never more than ``--window`` samples ahead of the node's per-sample ``fdi/status`` output, so
the run is lossless (every sample's status is counted) at the rate the node sustains, which
is reported. The node's CPU (user + system from /proc, all its threads: executor, DDS,
messaging) over the feed, divided by K·N, is the CPU per actuator-sample. ``--pair`` also
measures the composed single-actuator ``pair`` (estimator + detector, one process) the same
way (its estimates counted on ``fdi/estimate``), the "separate pairs" figure: N pairs cost
N times it. ``--relay`` also measures the messaging floor: a node that does no work (the
fleet's lean executor, the same two raw subscriptions, and per measurement one publication
of the bytes of a recorded one-actuator ``fdi/status`` message), so the figure is what the
rclpy and Fast DDS calls alone cost per sample. Prints a table; ``--json`` writes the figures. Needs the ROS wheels; runs in its
own ROS domain (``ROS_DOMAIN_ID`` from the environment, LOCALHOST discovery). ``fdi bench
--only fleet`` runs it (:func:`run`, with the pair) among the other figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


CLK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK


def data():
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.paramfile import bag_path

    d = read_actuator_bag(bag_path("set4_nofault"))
    return d.n_m, d.s_m, d.n_ref


class Feeder:
    def __init__(self, count_topic: str, meas_topic: str, cmd_topic: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fleet_bench", context=self.ctx)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.JS = JointState
        self.meas = self.node.create_publisher(JointState, meas_topic, qos)
        self.cmd = self.node.create_publisher(JointState, cmd_topic, qos)
        self.count = 0
        self.sub = self.node.create_subscription(DiagnosticArray, count_topic, self._got, qos, raw=True)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _got(self, _):
        self.count += 1

    def spin(self, t=0.0):
        self.ex.spin_once(timeout_sec=t)

    def matched(self):
        return (self.meas.get_subscription_count() >= 1 and self.cmd.get_subscription_count() >= 1
                and self.sub.get_publisher_count() >= 1)

    def msg(self, t_ns, names, pos, vel):
        m = self.JS()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        m.name = names
        m.position = pos
        m.velocity = vel
        return m

    def close(self):
        import rclpy
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def measure(kind: str, N: int, K: int, rate: float, window: int, tmp: Path) -> dict:
    from fdi_ros.nodes.harness import NodeProcess, write_params_file

    n_m, s_m, n_ref = data()
    if kind == "fleet":
        names = [f"a{i}" for i in range(N)]
        p = {"actuators": names, "publish_status": True, "pairing_timeout": 1.0}
        for a in names:
            p.update({f"{a}.motor_joint": f"{a}_motor", f"{a}.servo_joint": f"{a}_servo",
                      f"{a}.command.joint": f"{a}_motor"})
        pf = write_params_file(tmp / f"fleet{N}.yaml", {"fleet": p})
        args, count_topic = ["--params-file", str(pf)], "fdi/status"
        jnames = [j for a in names for j in (f"{a}_motor", f"{a}_servo")]
        cnames = [f"{a}_motor" for a in names]
    elif kind == "relay":
        N = 1
        args, count_topic = [], "fdi/status"
        jnames, cnames = ["a0_motor", "a0_servo"], ["a0_motor"]
    else:
        N = 1
        pf = write_params_file(tmp / "pair.yaml", {"estimator": {"preset": "ekf_nl", "pairing_timeout": 1.0},
                                                   "detector": {"preset": "detector_ekf_nl"}})
        args, count_topic = ["--params-file", str(pf)], "fdi/estimate"
        jnames, cnames = ["motor", "servo"], ["motor"]
    feeder = Feeder(count_topic, "actuator/joint_states", "actuator/speed_command")
    node = _relay_process(tmp) if kind == "relay" else NodeProcess(kind, args, log_dir=tmp)
    try:
        end = time.monotonic() + 120
        while not feeder.matched():
            feeder.spin(0.05)
            if node.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f"{kind} did not start: {node.output()[-2000:]}")
        nan = float("nan")
        L = len(n_m)
        # warm-up: 50 samples (numba loads, first messages), not counted
        W0 = 50
        msgs = []
        for k in range(W0 + K):
            j = k % L
            t_ns = (k + 1) * 10_000_000
            pos, vel = [], []
            for _ in range(N):
                pos += [nan, float(s_m[j])]
                vel += [float(n_m[j]), nan]
            msgs.append((feeder.msg(t_ns, cnames, [], [float(n_ref[j])] * N),
                         feeder.msg(t_ns, jnames, pos, vel)))
        for k in range(W0):
            feeder.cmd.publish(msgs[k][0])
            feeder.meas.publish(msgs[k][1])
        end = time.monotonic() + 120
        while feeder.count < W0:
            feeder.spin(0.01)
            if time.monotonic() > end:
                raise RuntimeError(f"warm-up lost samples: {feeder.count}/{W0}")
        c0, t0 = cpu_s(node.proc.pid), time.monotonic()
        sent = W0
        period = 1.0 / rate
        while feeder.count < W0 + K:
            now = time.monotonic()
            while sent < W0 + K and sent - feeder.count < window and now >= t0 + (sent - W0) * period:
                feeder.cmd.publish(msgs[sent][0])
                feeder.meas.publish(msgs[sent][1])
                sent += 1
            feeder.spin(0.0005)
            if now - t0 > 300:
                raise RuntimeError(f"lost samples: {feeder.count - W0}/{K} after 300 s")
        t1 = time.monotonic()
        c1 = cpu_s(node.proc.pid)
        lost = W0 + K - feeder.count
    finally:
        node.stop()
        feeder.close()
    cpu = c1 - c0
    return {"kind": kind, "N": N, "K": K, "lost": lost, "seconds": round(t1 - t0, 3),
            "rate_hz": round(K / (t1 - t0), 1), "cpu_s": round(cpu, 3),
            "cpu_ms_per_sample": round(cpu / K * 1e3, 4),
            "cpu_ms_per_actuator_sample": round(cpu / (K * N) * 1e3, 4)}


def _relay_payload() -> bytes:
    """The bytes of a one-actuator per-sample ``fdi/status`` message (both fault statuses
    with their values), as the fleet node writes it for a fault-free sample."""
    from fdi_ros.fleet.monitor import Fleet, specs_from_params
    from fdi_ros.fleet.status import FleetStatuses
    from fdi_ros.status_throttle import StatusThrottle

    n_m, s_m, n_ref = data()
    import numpy as np
    fleet = Fleet(specs_from_params({"actuators": ["a0"]}))
    statuses = FleetStatuses("fleet: ", fleet, StatusThrottle(1.0))
    buf = None
    for k in range(5):
        Y = np.array([[float(n_m[k]), float(s_m[k]) / float(fleet.alpha[0])]])
        outcomes = fleet.step((k + 1) * 10_000_000, Y, [None], np.array([float(n_ref[k])]), [None])
        buf, _ = statuses.sample((k + 1) * 10_000_000, outcomes, True)
    return bytes(buf)


def relay_main() -> int:
    """The relay node (``--relay-node``): two raw subscriptions, one raw publication of a
    fixed payload per measurement, spun by the fleet's lean executor."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from fdi_ros.nodes._common import spin_lean

    payload = _relay_payload()
    rclpy.init()
    node = Node("relay")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(DiagnosticArray, "fdi/status", qos)
    node.create_subscription(JointState, "actuator/speed_command", lambda b: None, qos, raw=True)
    node.create_subscription(JointState, "actuator/joint_states", lambda b: pub.publish(payload), qos, raw=True)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        spin_lean([node], ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _relay_process(log_dir):
    """The relay node as a subprocess (``--relay-node``), with NodeProcess's interface."""
    from fdi_ros.nodes.harness import NodeProcess

    class RelayProcess(NodeProcess):
        def command(self, node):
            return [sys.executable, os.path.abspath(__file__), "--relay-node"]

    return RelayProcess("relay", log_dir=log_dir)


def _claim_domain():
    """A free ROS domain for this run (as the tests hold theirs), unless ROS_DOMAIN_ID is set;
    → the lock file to keep open (None when the environment chose)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if "ROS_DOMAIN_ID" in os.environ:
        return None
    import fcntl
    for dom in range(1 + os.getpid() % 101, 1 + os.getpid() % 101 + 101):
        dom = 1 + (dom - 1) % 101
        lock = open(Path(tempfile.gettempdir()) / f"fdi_ros_domain_{dom}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        os.environ["ROS_DOMAIN_ID"] = str(dom)
        return lock
    return None


def run(ns=(1, 8, 32, 100), samples: int = 0, rate: float = 1000.0, window: int = 100,
        pair: bool = True, quick: bool = False, relay: bool = False) -> dict:
    """The benchmark (see the module docstring): → {"rows": [one dict per node and N], …}.
    ``samples`` per N (0: 20000/N, at least 300, at most 3000); ``quick``: N = 1 and 4, 200
    samples (the smoke test; figures meaningless)."""
    if quick:
        ns, samples = (1, 4), samples or 200
    lock = _claim_domain()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as td:
            tmp = Path(td)
            if relay:
                rows.append(measure("relay", 1, samples or 3000, rate, window, tmp))
                print(json.dumps(rows[-1]), flush=True)
            if pair:
                rows.append(measure("pair", 1, samples or 1000, rate, window, tmp))
                print(json.dumps(rows[-1]), flush=True)
            for N in ns:
                K = samples or int(min(3000, max(300, 20000 // N)))
                rows.append(measure("fleet", N, K, rate, window, tmp))
                print(json.dumps(rows[-1]), flush=True)
    finally:
        if lock is not None:
            lock.close()
    out = {"name": "fleet", "rate_cap_hz": rate, "window": window, "rows": rows,
           "cpu_ms_per_actuator_sample": {str(r["N"]): r["cpu_ms_per_actuator_sample"]
                                          for r in rows if r["kind"] == "fleet"}}
    p = next((r for r in rows if r["kind"] == "pair"), None)
    if p:
        out["pair_cpu_ms_per_sample"] = p["cpu_ms_per_sample"]
    f = next((r for r in rows if r["kind"] == "relay"), None)
    if f:
        out["relay_cpu_ms_per_sample"] = f["cpu_ms_per_sample"]
    return out


def print_result(res: dict) -> None:
    """The table: per node and N the samples, losses, rate, CPU per sample and per
    actuator-sample, and the N-separate-pairs CPU per sample beside it."""
    rows = res["rows"]
    pair = next((r for r in rows if r["kind"] == "pair"), None)
    print(f"\n{'node':<6} {'N':>4} {'samples':>7} {'lost':>4} {'rate Hz':>8} {'CPU ms/sample':>13} "
          f"{'CPU ms/actuator-sample':>22} {'N pairs ms/sample':>17}")
    for r in rows:
        sep = f"{pair['cpu_ms_per_sample'] * r['N']:.3f}" if pair else "-"
        print(f"{r['kind']:<6} {r['N']:>4} {r['K']:>7} {r['lost']:>4} {r['rate_hz']:>8.1f} "
              f"{r['cpu_ms_per_sample']:>13.4f} {r['cpu_ms_per_actuator_sample']:>22.4f} {sep:>17}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 8, 32, 100])
    ap.add_argument("--samples", type=int, default=0,
                    help="samples per N (default: 20000/N, at least 300, at most 3000)")
    ap.add_argument("--rate", type=float, default=1000.0, help="feed rate cap [Hz]")
    ap.add_argument("--window", type=int, default=100, help="samples in flight at most")
    ap.add_argument("--pair", action="store_true", help="also the single-actuator pair")
    ap.add_argument("--relay", action="store_true", help="also the messaging floor (relay node)")
    ap.add_argument("--relay-node", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    if a.relay_node:
        return relay_main()
    res = run(a.n, a.samples, a.rate, a.window, a.pair, relay=a.relay)
    print_result(res)
    if a.json:
        Path(a.json).write_text(json.dumps(res["rows"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
