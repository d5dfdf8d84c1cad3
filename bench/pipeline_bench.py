"""ROS pipeline benchmarks for ``fdi bench`` (``bench/fdi_bench.py``): replay → estimator → detector as three processes.

Every timing comes from DDS itself: the benchmark's listener (:class:`_RawListener`)
subscribes raw and reads each message's ``source_timestamp`` (the publisher's wall clock when
it wrote the sample) and ``received_timestamp`` (when this process's DDS layer received it)
from its message info, so its own Python queueing never enters a figure (the earlier method,
arrival times in the listener's executor at both ends, was off by its queueing, down to
negative latencies).

``pipeline_rate``: the whole bag set4 (300 measurements) replayed at increasing rates; per
rate the number of measurements diagnosed on ``/diagnostics`` (distinct stamps of the
detector's statuses) against the number published; the highest rate without loss is
reported. ``pipeline_latency``: at 1× (100 Hz), per measurement, from the replay's
publication of it to the detector's publication of its ``/diagnostics`` array and to that
array's reception by the listener, median/p90/p99/max, with the hops on the way (command of
the same stamp, estimate); per node set-up (``LATENCY_VARIANTS``: rclpy's executor and typed
messages as before, the shipped defaults, the defaults under SCHED_FIFO, the composed pair
with and without SCHED_FIFO, with its intra-process handoff and without it, pinned to one
CPU), per round and over all rounds' samples together. Uses the
launch-free harness, a domain id of its own and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``;
the estimator runs the compiled backend (``backend:=numba``).

``pipeline_multi``: ten actuators, i.e. ten estimator+detector pairs in namespaces
``/act0`` … ``/act9`` (20 processes), each fed at 1× (100 Hz) by its own replay of a bag
of continuous stamps (the shipped sets concatenated); per node the CPU it used during the
replay (utime + stime from ``/proc/<pid>/stat`` over the wall time), the machine's total
CPU (``/proc/stat``, other users included) and per pair: the measurements diagnosed (of
3,000), the estimator's own counters (received, processed; its latest status), and the
latency of each diagnosis (the detector's publication after the replay's publication of
the measurement: DDS source timestamps, independent of the listener's speed), median, p99,
max and the first and last tenth of the run: a pair falls behind when a sample is never
diagnosed or its latency grows by more than 100 ms over the run (a backlog).
``pipeline_memory``: one pair, the
resident size (``VmRSS`` of ``/proc/<pid>/status``) of replay, estimator and detector at the
start and through a looped replay at a high rate until one hour of bag time has been
processed (a 60 s bag looped 60 times at 10x, ``FDI_BENCH_MEMORY_RATE``; each loop jumps
back, which resets the filter as a looped bag does; samples dropped by an overloaded machine
are made up by more loops, up to a wall-time limit): RSS at start (before the first sample),
after the first loop, at a quarter, at the end, growth. Every hop uses the nodes' default
QoS depth (1,000; ``FDI_BENCH_MEMORY_QOS_DEPTH``) and the replay flow control
``max_unacked:=500`` (``FDI_BENCH_MEMORY_MAX_UNACKED``, 0 = off): a DDS writer keeps the memory
of its largest backlog of unacknowledged samples (bounded by the depth), so the earlier depth
of 20,000 without flow control let every load spike raise the replay's and the estimator's
RSS for good. The listeners keep only (timestamps, stamp, name) per message, not the messages.
"""
from __future__ import annotations

import os
import statistics
import struct
import tempfile
import time
from pathlib import Path


def _env():
    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 80)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def warm_kernel() -> float:
    """Build the estimator's filter once in this process (``backend: numba``), so that numba
    compiles the kernel and writes its on-disk cache before node processes start: on a cold
    cache (a changed ``estimation/backends/actuator_numba.py``) every node would compile it at start-up (≈ 40 s
    of CPU each under load, measured 20:07; twenty at once in ``pipeline_multi``). Returns
    the seconds it took; best effort (errors are left to the nodes to report)."""
    t0 = time.monotonic()
    try:
        from fdi_ros.estimation.config import EKFConfig
        from fdi_ros.estimation.ekf import ParameterEKF
        from fdi_ros.paramfile import config_path, load_params
        ParameterEKF(EKFConfig.from_dict(dict(load_params(config_path("ekf_nl"), "estimator"),
                                              backend="numba")))
    except Exception:
        pass
    return time.monotonic() - t0


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def peek_array(b):
    """(header stamp [ns], name of the first status or '') of the little-endian CDR bytes of
    a ``DiagnosticArray``; None if they do not parse. Only the fields it needs are read."""
    try:
        if len(b) < 16 or b[1] != 1:
            return None
        sec, nsec = _STAMP.unpack_from(b, 4)
        n, = _U32.unpack_from(b, 12)
        o = 16 + n
        o += -o % 4
        count, = _U32.unpack_from(b, o)
        st = sec * 1_000_000_000 + nsec
        if not count:
            return st, ""
        o += 5                                  # count, level octet
        o += -o % 4
        n, = _U32.unpack_from(b, o)
        return st, b[o + 4:o + 3 + n].decode()
    except (struct.error, UnicodeDecodeError, IndexError):
        return None


def peek_stamp(b):
    """Header stamp [ns] of the little-endian CDR bytes of any message starting with a
    ``std_msgs/Header`` (JointState, DiagnosticArray); None if too short."""
    if len(b) < 12 or b[1] != 1:
        return None
    sec, nsec = _STAMP.unpack_from(b, 4)
    return sec * 1_000_000_000 + nsec


def set_sched(priority: int) -> str:
    """SCHED_FIFO ``priority`` (0: SCHED_OTHER) for every thread of this process."""
    if priority:
        from fdi_ros.nodes._common import apply_sched
        return apply_sched(priority)
    for t in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(t), os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    return "normal scheduler"


class _RawListener:
    """The benchmark's listener: raw subscriptions (no deserialisation; only the header stamp
    and the first status name are read from the CDR bytes), every queued message taken per
    executor wake, and each message's DDS timestamps from its message info:
    ``source_timestamp`` (the publisher's wall clock when it wrote it) and
    ``received_timestamp`` (when this process's DDS layer received it, before any Python
    queueing). Latencies are differences of these, one clock (CLOCK_REALTIME) on one machine:
    the listener's own executor delays no longer enter them.

    ``diag``: [(received_ns, stamp_ns, status-name prefix, source_ns)] of every
    ``/diagnostics`` array except the estimators' (those are parsed and kept as the latest
    ``{key: value}`` per prefix in ``est``); ``stamps[topic]``: {stamp: (source_ns,
    received_ns)} of the first message per stamp; ``quiet(topic)``: a best-effort depth-1
    subscription on a node that is never spun (it only makes a replay's
    ``wait_for_subscribers`` count this process on that topic, at no cost).

    ``mode`` (FDI_BENCH_LISTENER): ``lean`` (default) waits on ``/diagnostics`` alone (one
    ``rcl`` wait set, no executor) and takes the topics it only timestamps (measurements,
    commands, estimates: ``watch_stamps``) right after each ``/diagnostics`` message, when
    the measured chain is done, and at least every 50 ms; their DDS timestamps are the same
    whenever they are taken. So the measuring process wakes once per sample, as a dashboard
    subscribed to ``/diagnostics`` does, instead of three times with rclpy's executor at the
    moments the pipeline works (``executor``: as before 2026-12-14, for comparison)."""

    def __init__(self, name="fdi_bench", depth=10000, mode=None):
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, context=self.ctx)
        self.idle = Node(name + "_quiet", context=self.ctx)    # never spun
        self.qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST)
        self.qos_quiet = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                                    history=HistoryPolicy.KEEP_LAST)
        self.lock = threading.Lock()
        self.diag = []
        self.est = {}
        self.stamps = {}
        self.subs = {}
        self.mode = mode or os.environ.get("FDI_BENCH_LISTENER", "lean")
        if self.mode not in ("lean", "executor"):
            raise SystemExit(f"FDI_BENCH_LISTENER: expected 'lean' or 'executor', got {self.mode!r}")
        self._woken = []         # lean: (subscription, handle) waited on
        self._taken = []         # lean: (subscription, handle) taken after each wake
        self._version = 0
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = False
        self.cpu0 = os.times()
        self.thread = threading.Thread(target=self._spin_lean if self.mode == "lean" else self._spin,
                                       daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop and self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop or not self.ctx.ok():
                    return
                raise

    def _spin_lean(self):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        def take_all(sub, handle):
            while True:
                with sub.handle:
                    r = sub.handle.take_message(sub.msg_type, True)
                if r is None:
                    return
                handle(r[0], r[1])
        while not self._stop and self.ctx.ok():
            version, woken, taken = self._version, list(self._woken), list(self._taken)
            if not woken:
                time.sleep(0.01)
                for sub, handle in taken:
                    take_all(sub, handle)
                continue
            with self.ctx.handle:
                ws = _rclpy.WaitSet(len(woken), 0, 0, 0, 0, 0, self.ctx.handle)
            while not self._stop and self.ctx.ok() and version == self._version:
                ws.clear_entities()
                for sub, _h in woken:
                    with sub.handle:
                        ws.add_subscription(sub.handle)
                ws.wait(50_000_000)
                ready = ws.get_ready_entities("subscription")
                for sub, handle in woken:
                    if sub.handle.pointer in ready:
                        take_all(sub, handle)
                for sub, handle in taken:
                    take_all(sub, handle)

    def _subscribe(self, topic, msg_type, handle, wake=True):
        if self.mode == "lean":
            sub = self.node.create_subscription(msg_type, topic, lambda *a: None, self.qos, raw=True)
            self.subs[topic] = sub
            (self._woken if wake else self._taken).append((sub, handle))
            self._version += 1
            return
        holder = []

        def cb(b, info):
            handle(b, info)
            sub = holder[0]
            while True:                          # the rest of the queue in this wake
                with sub.handle:
                    r = sub.handle.take_message(sub.msg_type, True)
                if r is None:
                    return
                handle(r[0], r[1])
        holder.append(self.node.create_subscription(msg_type, topic, cb, self.qos, raw=True))
        self.subs[topic] = holder[0]

    def watch_diagnostics(self, topic="/diagnostics", status_topics=("fdi/status",)):
        """The estimators' statuses from ``topic`` (the latest per node) and every detector
        decision from ``status_topics`` (the detectors' per-sample stream)."""
        from diagnostic_msgs.msg import DiagnosticArray

        from fdi_ros.nodes.cdr import parse_array
        diag, est, lock = self.diag, self.est, self.lock

        def handle_status(b, info):
            p = peek_array(b)
            if p is None:
                return
            pre = p[1].split(":", 1)[0]
            if pre.endswith("estimator"):
                arr = parse_array(b)
                if arr and arr[2]:
                    with lock:
                        est[pre] = arr[2][0][4]

        def handle(b, info):
            p = peek_array(b)
            if p is None:
                return
            st, name = p
            pre = name.split(":", 1)[0]
            with lock:
                diag.append((info["received_timestamp"], st, pre, info["source_timestamp"]))
        self._subscribe(topic, DiagnosticArray, handle_status)
        for t in status_topics:
            self._subscribe(t, DiagnosticArray, handle)

    def watch_stamps(self, topic, msg_type):
        d = self.stamps.setdefault(topic, {})
        lock = self.lock

        def handle(b, info):
            st = peek_stamp(b)
            if st is not None and st not in d:
                with lock:
                    d[st] = (info["source_timestamp"], info["received_timestamp"])
        self._subscribe(topic, msg_type, handle, wake=False)

    def quiet(self, topic, msg_type):
        self.idle.create_subscription(msg_type, topic, lambda m: None, self.qos_quiet)

    def publishers(self, topic="/diagnostics") -> int:
        return self.subs[topic].get_publisher_count()

    def wait_for(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred():
                    return True
            time.sleep(0.05)
        raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")

    def cpu_seconds(self) -> float:
        """CPU [s] of this process (the listener's thread is nearly all of it) since start."""
        t = os.times()
        return (t.user - self.cpu0.user) + (t.system - self.cpu0.system)

    def close(self):
        import rclpy

        self._stop = True
        self.thread.join(5)
        try:
            self.executor.shutdown()
            self.node.destroy_node()
            self.idle.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.ctx)


class _Pipeline:
    """Estimator + detector processes and a :class:`_RawListener` on their topics, the
    measurements and the estimates. ``node_args``: extra ``--ros-args`` of both nodes
    (e.g. ``-p sched_priority:=50``), ``per_node``: {node: extra ``--ros-args`` of that one}.
    ``composed``: both nodes in one process, the composed ``pair`` (``nodes/pair.py``), with
    the same parameter file (``node_args`` apply to both nodes; ``per_node`` to the pair)."""

    def __init__(self, tmp: str, backend: str = "numba", node_args=(), per_node=None, composed=False):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from fdi_ros.nodes.harness import NodeProcess

        _env()
        self.pfile = _node_params(tmp, backend=backend)
        self.tmp = tmp
        self.listener = lis = _RawListener(name="fdi_bench")
        lis.watch_diagnostics()
        lis.watch_stamps("actuator/joint_states", JointState)
        # the estimates' publication times (the hops; FDI_BENCH_LATENCY_HOPS=0: off): a second
        # subscriber of fdi/estimate makes the estimator send every estimate twice (no
        # difference beyond the noise measured: median 1.34-1.60 ms either way, load 6-9)
        self.hops = os.environ.get("FDI_BENCH_LATENCY_HOPS", "1") == "1"
        if self.hops:
            lis.watch_stamps("fdi/estimate", DiagnosticArray)
        # on the command topic too (publication times; the replay waits for listener + estimator on both)
        lis.watch_stamps("actuator/speed_command", JointState)
        per_node = per_node or {}
        self.procs = [NodeProcess(k, ["--params-file", str(self.pfile), *node_args, *per_node.get(k, ())],
                                  log_dir=tmp, name=k)
                      for k in (("pair",) if composed else ("estimator", "detector"))]

        def ready():
            if any(p.poll() is not None for p in self.procs):
                raise RuntimeError("a node exited: " + " | ".join(p.output()[-500:] for p in self.procs))
            # the estimate's subscribers: the detector (and this listener)
            return lis.publishers() >= 2 and (not self.hops or lis.publishers("fdi/estimate") >= 1) and \
                int(lis.est.get("estimator", {}).get("estimate_subscribers", "0")) >= 1 + self.hops
        try:   # long enough for numba to compile the kernel on a cold cache under load
            lis.wait_for(ready, 240, "estimator and detector to start")
        except BaseException:
            self.close()                 # no orphaned node processes
            raise

    def estimator_status(self) -> dict:
        with self.listener.lock:
            return dict(self.listener.est.get("estimator", {}))

    def replay(self, rate: float, bag: str = "set4", timeout: float = 60.0, wait_n: int = 1, replay_args=()):
        """Replay the bag once at ``rate``; returns (published stamps, {stamp: (detector's
        source_ns, received_ns)} of the first detector status array per stamp)."""
        from fdi_ros.bagio.actuator_bag import read_actuator_bag
        from fdi_ros.paramfile import bag_path
        from fdi_ros.nodes.harness import NodeProcess

        lis = self.listener
        path = Path(bag) if Path(str(bag)).exists() else bag_path(bag)
        data = read_actuator_bag(path)
        stamps = [int(s) for s in data.t0_ns + (data.t * 1e9).round().astype("int64")]
        with lis.lock:
            mark = len(lis.diag)
            for d in lis.stamps.values():
                d.clear()
        rp = NodeProcess("replay", ["-p", f"bag:={path}", "-p", f"rate:={float(rate)}",
                                    "-p", f"wait_for_subscribers:={int(wait_n)}", "-p", "progress_period:=0.0",
                                    *replay_args], log_dir=self.tmp)
        try:
            rp.wait(timeout + len(stamps) / (100.0 * rate))
        finally:
            rp.stop()
        self.replay_output = rp.output()
        last = stamps[-1]
        seen = {}

        def have_last():
            for rcv, st, pre, src in lis.diag[mark:]:
                if pre == "detector":
                    seen.setdefault(st, (src, rcv))
            return last in seen
        try:
            lis.wait_for(have_last, 5.0, "the last sample's diagnostics")
        except TimeoutError:
            pass
        time.sleep(0.5)
        with lis.lock:
            have_last()
        return stamps, seen

    def close(self):
        for p in self.procs:
            p.stop()
        self.listener.close()


# ----------------------------------------------------------------------------- /proc readers
def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s] from /proc/<pid>/stat."""
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for ln in fh:
            if ln.startswith("VmRSS:"):
                return int(ln.split()[1]) / 1024
    return float("nan")


def machine_cpu() -> tuple:
    """(busy, total) jiffies of all cores from /proc/stat."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    return sum(v) - idle, sum(v)


def loadavg() -> str:
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


def continuous_bag(path, seconds: float, sets=("set1", "set2", "set3", "set4")) -> int:
    """The shipped sets concatenated end to end with continuous stamps (10 ms) to
    ``seconds`` of bag time, as an MCAP bag at ``path``; returns the number of samples."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fdi_ros.bagio.actuator_bag import (JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore,
                                      joint_state, read_actuator_bag)
    from fdi_ros.paramfile import bag_path
    ts = _typestore()
    segs = [read_actuator_bag(bag_path(s)) for s in sets]
    n_total = int(round(seconds / 0.01))
    nan = float("nan")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        cc = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        k = 0
        while k < n_total:
            for d in segs:
                for i in range(len(d.t)):
                    if k >= n_total:
                        break
                    t_ns = k * 10_000_000
                    m = joint_state(ts, t_ns, "actuator", ["motor", "servo"], [nan, d.s_m[i]], [d.n_m[i], nan])
                    w.write(cm, t_ns, ts.serialize_cdr(m, JS_TYPE))
                    c = joint_state(ts, t_ns, "actuator", ["motor"], [], [d.n_ref[i]])
                    w.write(cc, t_ns, ts.serialize_cdr(c, JS_TYPE))
                    k += 1
    return n_total


def _node_params(tmp, qos_depth=None, backend="numba"):
    from fdi_ros.paramfile import config_path, load_params
    from fdi_ros.nodes.harness import write_params_file
    est = dict(load_params(config_path("ekf_nl"), "estimator"), backend=backend, diagnostics_period=1.0)
    det = load_params(config_path("detector_ekf_nl"), "detector")
    if qos_depth:
        est["qos_depth"] = det["qos_depth"] = int(qos_depth)
    return write_params_file(Path(tmp) / "params.yaml", {"estimator": est, "detector": det})


def run_multi(tmp: str, quick: bool, pairs: int = 10) -> dict:
    """Ten namespaced estimator+detector pairs at 100 Hz each (see the module docstring).
    FDI_BENCH_MULTI_SCHED_PRIORITY (default 0): ``sched_priority`` of every node and replay;
    FDI_BENCH_MULTI_PAIR=1: each pair as one composed ``pair`` process (10 processes, CPU per
    pair process) instead of an estimator and a detector process (20)."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401  (loads the type support)
    from sensor_msgs.msg import JointState

    from fdi_ros.nodes.harness import NodeProcess
    _env()
    seconds = 3.0 if quick else 30.0
    prio = int(os.environ.get("FDI_BENCH_MULTI_SCHED_PRIORITY", "0"))
    sched = ["-p", f"sched_priority:={prio}"] if prio else []
    composed = os.environ.get("FDI_BENCH_MULTI_PAIR", "0") == "1"
    bag = Path(tmp) / "cont"
    n = continuous_bag(bag, seconds)
    pfile = _node_params(tmp)
    lis = _RawListener(name="fdi_bench_multi")
    nss = [f"act{i}" for i in range(pairs)]
    lis.watch_diagnostics(status_topics=[f"/{ns}/fdi/status" for ns in nss])
    for ns in nss:    # publication times of the measurements; the commands only counted as matched
        lis.watch_stamps(f"/{ns}/actuator/joint_states", JointState)
        lis.quiet(f"/{ns}/actuator/speed_command", JointState)
    procs = {}
    try:
        for ns in nss:
            for node in (("pair",) if composed else ("estimator", "detector")):
                procs[f"{ns}/{node}"] = NodeProcess(node, ["--params-file", str(pfile), "-r", f"__ns:=/{ns}",
                                                           *sched], log_dir=tmp, name=f"{ns}_{node}")

        def ready():
            for k, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{k} exited: {p.output()[-500:]}")
            return all(int(lis.est.get(f"{ns}/estimator", {}).get("estimate_subscribers", "0")) >= 1
                       for ns in nss) and lis.publishers() >= 2 * pairs
        lis.wait_for(ready, 300, f"{pairs} estimator+detector pairs to start")
        with lis.lock:
            mark = len(lis.diag)
        lis_cpu0 = lis.cpu_seconds()
        # each replay waits for its estimator and this listener on both topics
        reps = [NodeProcess("replay", ["-p", f"bag:={bag}", "-p", "rate:=1.0", "-p", "wait_for_subscribers:=2",
                                       "-p", "progress_period:=0.0", "-r", f"__ns:=/{ns}", *sched],
                            log_dir=tmp, name=f"{ns}_replay") for ns in nss]
        cpu0 = {k: cpu_seconds(p.proc.pid) for k, p in procs.items()}
        m0, w0 = machine_cpu(), time.monotonic()   # replays: CPU from their start (just now)
        load0 = loadavg()
        rep_cpu = {ns: 0.0 for ns in nss}
        t_end = time.monotonic() + seconds * 3 + 60
        while any(r.poll() is None for r in reps) and time.monotonic() < t_end:
            for ns, r in zip(nss, reps):   # last reading before each replay exits
                if r.poll() is None:
                    try:
                        rep_cpu[ns] = cpu_seconds(r.proc.pid)
                    except OSError:
                        pass
            time.sleep(0.5)
        rep_rc = [r.poll() for r in reps]
        for r in reps:
            r.stop()
        cpu1 = {k: cpu_seconds(p.proc.pid) for k, p in procs.items()}
        m1, w1 = machine_cpu(), time.monotonic()
        load1 = loadavg()
        lis_cpu = lis.cpu_seconds() - lis_cpu0
        last = (n - 1) * 10_000_000

        def all_last():
            got = {pre for _, st, pre, _ in lis.diag[mark:] if st == last}
            return all(f"{ns}/detector" in got for ns in nss)
        # wait until every pair's last diagnosis is in (at most 60 s); the nodes were stopped
        # from being measured above, their output still arrives
        try:
            lis.wait_for(all_last, 60, "every pair's last diagnosis")
        except TimeoutError:
            pass
        # then one more estimator status per pair (every 1 s) with its final counters
        t_st = time.monotonic() + 2.5
        while time.monotonic() < t_st:
            time.sleep(0.1)
        drain_s = time.monotonic() - w1
        with lis.lock:
            rows = list(lis.diag[mark:])
            est_end = {ns: dict(lis.est.get(f"{ns}/estimator", {})) for ns in nss}
            meas = {ns: dict(lis.stamps[f"/{ns}/actuator/joint_states"]) for ns in nss}
    finally:
        for p in procs.values():
            p.stop()
        lis.close()
    wall = w1 - w0
    per_pair = []
    published = {k * 10_000_000 for k in range(n)}   # (STALE statuses carry other stamps)
    for ns in nss:
        first = {}
        for rcv, st, pre, src in rows:
            if pre == f"{ns}/detector" and st in published:
                first.setdefault(st, src)
        ms = meas[ns]
        # latency of each diagnosis: the detector's publication of /diagnostics (DDS source
        # timestamp) after the replay's publication of the measurement, in stamp order
        lat = [(first[s] - ms[s][0]) / 1e6 for s in sorted(first) if s in ms]
        if lat:
            q = len(lat) // 10 or 1
            srt = sorted(lat)
            lat_med, lat_p99, lat_max = statistics.median(lat), _pct(srt, 0.99), srt[-1]
            lag_first, lag_last = statistics.median(lat[:q]), statistics.median(lat[-q:])
        else:
            lat_med = lat_p99 = lat_max = lag_first = lag_last = float("nan")
        if composed:                 # one process: its CPU counted as the estimator's
            est_cpu = (cpu1[f"{ns}/pair"] - cpu0[f"{ns}/pair"]) / wall
            det_cpu = 0.0
        else:
            est_cpu = (cpu1[f"{ns}/estimator"] - cpu0[f"{ns}/estimator"]) / wall
            det_cpu = (cpu1[f"{ns}/detector"] - cpu0[f"{ns}/detector"]) / wall
        ev = est_end[ns]
        e_proc = int(ev.get("processed", "0"))
        e_meas = int(ev.get("measurements", "0"))
        e_pend = int(ev.get("pending", "0"))
        # behind: a sample never diagnosed, or a backlog that grew over the run (the last
        # tenth's diagnoses more than 100 ms later after their measurements than the first
        # tenth's: the pair processed less than 100 samples/s); a constant delay is not
        # falling behind and is reported as the latency
        behind = len(first) < n or not (lag_last - lag_first <= 100.0)
        per_pair.append({"ns": ns, "published": n, "measurements_seen": len(ms), "diagnosed": len(first),
                         "estimator_received": e_meas, "estimator_processed": e_proc,
                         "estimator_pending": e_pend, "estimator_scheduling": ev.get("scheduling", "?"),
                         "estimator_status": ev,      # its latest status: every counter, last_problem
                         "replay_cpu_percent": 100 * (rep_cpu[ns]) / wall,
                         "estimator_cpu_percent": 100 * est_cpu, "detector_cpu_percent": 100 * det_cpu,
                         # per sample (independent of the wall time, which includes the replays'
                         # start-up): at 100 Hz, x ms per sample = 10x % of a core
                         "estimator_cpu_ms_per_sample": 1e3 * est_cpu * wall / max(e_proc, 1),
                         "detector_cpu_ms_per_sample": 1e3 * det_cpu * wall / max(len(first), 1),
                         "latency_ms_median": lat_med, "latency_ms_p99": lat_p99, "latency_ms_max": lat_max,
                         "lag_ms_first_tenth": lag_first, "lag_ms_last_tenth": lag_last,
                         "falls_behind": bool(behind)})
    busy = (m1[0] - m0[0]) / max(m1[1] - m0[1], 1)
    return {"name": "pipeline_multi", "pairs": pairs, "bag_seconds": seconds, "rate_hz": 100.0,
            "sched_priority": prio, "composed": composed, "replay_exit_codes": rep_rc,
            "wall_s": wall, "listener_drain_s": drain_s, "pairs_detail": per_pair,
            "listener_cpu_percent": 100 * lis_cpu / wall,
            "nodes_cpu_percent_total": sum(r["estimator_cpu_percent"] + r["detector_cpu_percent"] for r in per_pair),
            "replays_cpu_percent_total": sum(r["replay_cpu_percent"] for r in per_pair),
            "estimator_cpu_percent_median": statistics.median(r["estimator_cpu_percent"] for r in per_pair),
            "detector_cpu_percent_median": statistics.median(r["detector_cpu_percent"] for r in per_pair),
            "estimator_cpu_ms_per_sample_median": statistics.median(r["estimator_cpu_ms_per_sample"] for r in per_pair),
            "detector_cpu_ms_per_sample_median": statistics.median(r["detector_cpu_ms_per_sample"] for r in per_pair),
            "machine_busy_percent_of_all_cores": 100 * busy, "cores": os.cpu_count(),
            "loadavg_start": load0, "loadavg_end": load1,
            "any_falls_behind": any(r["falls_behind"] for r in per_pair)}


def run_memory(tmp: str, quick: bool) -> dict:
    """RSS of replay, estimator and detector over one hour of bag time (see the docstring)."""
    from fdi_ros.nodes.harness import NodeProcess
    _env()
    seg = 10.0 if quick else 60.0
    total = 30.0 if quick else 3600.0
    rate = float(os.environ.get("FDI_BENCH_MEMORY_RATE", "10"))
    loops = int(round(total / seg))
    bag = Path(tmp) / "seg"
    n = continuous_bag(bag, seg)
    seg_ns = int(round(seg * 1e9)) + 1
    # QoS depth of every hop and the replay's flow control (see below and docs/PERFORMANCE.md)
    depth = int(os.environ.get("FDI_BENCH_MEMORY_QOS_DEPTH", "1000"))
    max_unacked = int(os.environ.get("FDI_BENCH_MEMORY_MAX_UNACKED", "500"))
    pace = os.environ.get("FDI_BENCH_MEMORY_PACE", "fdi/estimate")
    pfile = _node_params(tmp, qos_depth=depth)
    lis = _RawListener(name="fdi_bench_memory")
    lis.watch_diagnostics()
    procs = {k: NodeProcess(k, ["--params-file", str(pfile)], log_dir=tmp, name=k)
             for k in ("estimator", "detector")}
    samples = []
    try:
        def ready():
            for k, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{k} exited: {p.output()[-500:]}")
            return int(lis.est.get("estimator", {}).get("estimate_subscribers", "0")) >= 1 and lis.publishers() >= 2
        lis.wait_for(ready, 240, "estimator and detector to start")
        mark = len(lis.diag)
        rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p", "loop:=true",
                                    "-p", "wait_for_subscribers:=1", "-p", "progress_period:=0.0",
                                    "-p", f"qos_depth:={depth}", "-p", f"max_unacked:={max_unacked}"]
                         + (["-p", f"pace_topic:={pace}"] if pace else []), log_dir=tmp)
        allp = dict(procs, replay=rp)
        t0 = time.monotonic()
        samples.append((0.0, {k: rss_mb(p.proc.pid) for k, p in allp.items()}, 0))
        load0 = loadavg()
        need = loops * n
        deadline = t0 + total / rate * 4 + 120
        done, seen = 0, mark
        while time.monotonic() < deadline:
            time.sleep(0.5 if quick else 2.0)
            with lis.lock:   # bag stamps only (STALE statuses carry the wall clock)
                new = lis.diag[seen:]
            seen += len(new)
            done += sum(1 for _, st, _, _ in new if st < seg_ns)
            samples.append((time.monotonic() - t0, {k: rss_mb(p.proc.pid) for k, p in allp.items()}, done))
            if done >= need:
                break
        wall = time.monotonic() - t0
        rp.stop()
        load1 = loadavg()
        # the replay's flow-control figures (its latest end-of-loop line) and the estimator's
        # own counters (latest status): losses show as gaps / missing samples / resets
        loop_lines = [ln for ln in rp.output().splitlines() if "loop " in ln and " done" in ln]
        replay_acks = loop_lines[-1].split("restarting", 1)[-1].lstrip("; ") if loop_lines else ""
        with lis.lock:
            est_counts = {k: lis.est.get("estimator", {}).get(k) for k in
                          ("measurements", "processed", "time_jump_resets", "gaps", "missing_samples")}
    finally:
        for p in procs.values():
            p.stop()
        lis.close()
    done = samples[-1][2]
    # start: before the first sample (replay: its first reading once it published); warm:
    # the first reading after one loop (the first segment) was processed, i.e. after the
    # lazy imports and the compiled kernels' load; quarter: after a quarter of the samples
    first = next((x for x in samples if x[2] > 0), samples[-1])
    warm = next((x for x in samples if x[2] >= n), samples[-1])
    q = next((x for x in samples if x[2] >= need / 4), samples[-1])
    nodes = {}
    for k in ("replay", "estimator", "detector"):
        start = (first if k == "replay" else samples[0])[1][k]
        w, quarter, end = warm[1][k], q[1][k], samples[-1][1][k]
        nodes[k] = {"rss_mb_start": start, "rss_mb_after_first_loop": w, "rss_mb_quarter": quarter,
                    "rss_mb_end": end, "growth_mb": end - start, "growth_mb_after_first_loop": end - w,
                    "growth_mb_after_quarter": end - quarter,
                    "rss_mb_max": max(s[1][k] for s in samples)}
    return {"name": "pipeline_memory", "bag_seconds_processed": done * 0.01,
            "bag_seconds_target": total, "samples_diagnosed": done, "samples_target": need,
            "rate_x": rate, "segment_s": seg, "loops": loops, "wall_s": wall, "nodes": nodes,
            "qos_depth": depth, "replay_max_unacked": max_unacked, "replay_acks": replay_acks,
            "replay_pace_topic": pace,
            "estimator_counts": est_counts,
            "rss_samples": len(samples), "loadavg_start": load0, "loadavg_end": load1,
            "max_growth_mb": max(v["growth_mb"] for v in nodes.values()),
            "max_growth_mb_after_first_loop": max(v["growth_mb_after_first_loop"] for v in nodes.values())}


def run(name: str, quick: bool) -> dict:
    warm_kernel()
    if name == "pipeline_latency":
        return run_latency(quick)
    with tempfile.TemporaryDirectory(prefix="fdi_bench_") as tmp:
        if name == "pipeline_multi":
            return run_multi(tmp, quick)
        if name == "pipeline_memory":
            return run_memory(tmp, quick)
        # FDI_BENCH_RATE_PAIR=1: the composed pair (one process) instead of two node processes;
        # FDI_BENCH_RATE_CPU=<n>: the node processes pinned to CPU n (cpu_affinity)
        cpu = os.environ.get("FDI_BENCH_RATE_CPU", "")
        pl = _Pipeline(tmp, composed=os.environ.get("FDI_BENCH_RATE_PAIR", "0") == "1",
                       node_args=["-p", f"cpu_affinity:=[{int(cpu)}]"] if cpu else ())
        try:
            rates = [10.0] if quick else [10.0, 20.0, 40.0, 80.0, 160.0]
            rows = []
            for r in rates:
                # wait for 2 subscribers (listener + estimator), as pipeline_latency: with 1 the
                # listener alone could start the replay before the estimator matched (seen with
                # the pair 23:13: 0/300 and 92/300 diagnosed at 10x, the first 208 never received)
                stamps, seen = pl.replay(r, wait_n=2)
                got = sum(1 for s in stamps if s in seen)
                rows.append({"rate_x": r, "measurements_per_s": 100.0 * r,
                             "published": len(stamps), "diagnosed": got})
            ok = [row["measurements_per_s"] for row in rows if row["diagnosed"] == row["published"]]
            return {"name": name, "rows": rows, "max_lossless_measurements_per_s": max(ok) if ok else 0.0}
        finally:
            pl.close()


def _pct(lat, q):
    return lat[min(len(lat) - 1, int(round(q * (len(lat) - 1))))]


def _latency_stats(stamps, seen, meas, est, cmd=None) -> dict:
    """From each measurement's publication (the replay's DDS source timestamp) to the
    detector's publication of its ``/diagnostics`` (source timestamp) and to that array's
    arrival at the listener (received timestamp), [ms]; the two hops' medians on the way."""
    to_pub, to_arr, hop_est, hop_det, dds, gap = [], [], [], [], [], []
    cmd = cmd or {}
    for s in stamps:
        if s in seen and s in meas:
            t0 = meas[s][0]
            if s in cmd:
                gap.append((cmd[s][0] - t0) / 1e6)
            src, rcv = seen[s]
            to_pub.append((src - t0) / 1e6)
            to_arr.append((rcv - t0) / 1e6)
            dds.append((meas[s][1] - t0) / 1e6)
            if s in est:
                hop_est.append((est[s][0] - t0) / 1e6)
                hop_det.append((src - est[s][0]) / 1e6)
    if not to_arr:
        return {"samples": 0, "published": len(stamps)}
    out = {"samples": len(to_arr), "published": len(stamps), "_latencies_ms": list(to_arr)}
    for key, lat in (("latency_ms", to_arr), ("to_publication_ms", to_pub)):
        lat.sort()
        out.update({f"{key}_median": statistics.median(lat), f"{key}_p90": _pct(lat, 0.90),
                    f"{key}_p99": _pct(lat, 0.99), f"{key}_max": lat[-1], f"{key}_min": lat[0]})
    out["within_2ms_percent"] = 100.0 * sum(1 for x in to_arr if x <= 2.0) / len(to_arr)
    for key, lat in (("estimator_hop_ms", hop_est), ("detector_hop_ms", hop_det), ("dds_hop_ms", dds),
                     ("command_after_ms", gap)):
        if lat:
            lat.sort()
            out[key + "_median"] = statistics.median(lat)
            out[key + "_p99"] = _pct(lat, 0.99)
    return out


#: the node set-ups ``pipeline_latency`` compares (FDI_BENCH_LATENCY_VARIANTS, comma-separated):
#: ``single`` the nodes as they were before the lean executor and raw CDR became the defaults
#: (``executor:=single raw_cdr:=false``: rclpy's SingleThreadedExecutor, typed messages);
#: ``shipped`` the nodes' defaults; ``fifo`` the defaults with every process of the measured
#: path (replay, estimator, detector and the listener) under SCHED_FIFO 50
#: (``sched_priority:=50``); ``pair`` the defaults with estimator and detector composed in
#: one process (``nodes/pair.py``: one rclpy context, one lean executor, the intra-process
#: handoff of the estimates: its default), ``pair_fifo`` that under SCHED_FIFO 50;
#: ``pair_dds`` / ``pair_dds_fifo`` the pair without the handoff (``intra_process:=false``:
#: the detector takes the estimates over DDS, as before it); ``pair_cpu1`` the pair with all
#: its threads on CPU 1 (``cpu_affinity:=[1]``: the DDS receive thread wakes the executor's
#: thread on its own CPU instead of waking a second, idle one). A third element ``"pair"`` marks
#: the composed set-up. (With the handoff the detector publishes /diagnostics before the
#: estimator publishes the estimate: its hop "estimate -> /diagnostics published" is negative.)
LATENCY_VARIANTS = {
    "single": (0, ["-p", "executor:=single", "-p", "raw_cdr:=false"]),
    "shipped": (0, []),
    "fifo": (50, []),
    "pair": (0, [], "pair"),
    "pair_fifo": (50, [], "pair"),
    "pair_dds": (0, ["-p", "intra_process:=false"], "pair"),
    "pair_dds_fifo": (50, ["-p", "intra_process:=false"], "pair"),
    "pair_cpu1": (0, ["-p", "cpu_affinity:=[1]"], "pair"),
}
#: the variant whose figures ``pipeline_latency`` reports as its headline (``latency_ms_*``)
HEADLINE_VARIANT = "pair_cpu1"
#: (tried and not kept: ``cpu_affinity`` with the estimator on CPU 1 and replay, detector and
#: listener on CPU 0 under SCHED_FIFO: median 1.80/2.25 ms against 1.62/1.31 unpinned, one
#: round with a 300 ms tail, load 3.2-3.9)


def run_latency(quick: bool) -> dict:
    """Latency at 1x (100 Hz) over a continuous bag (20 s, 2,000 measurements; quick: set4),
    per variant (``LATENCY_VARIANTS``) ``rounds`` times (FDI_BENCH_LATENCY_ROUNDS, default
    2), each in a fresh pipeline, the variants interleaved round by round so that a load
    change hits them alike; the replay waits for the listener and the estimator (2
    subscribers) so no early sample is lost. (rclpy's experimental EventsExecutor was tried
    in place of the SingleThreadedExecutor: the nodes did not come up within 60 s and used a
    full core each, so it is not offered.)"""
    rounds = 1 if quick else int(os.environ.get("FDI_BENCH_LATENCY_ROUNDS", "2"))
    names = [v.strip() for v in os.environ.get("FDI_BENCH_LATENCY_VARIANTS",
                                               ",".join(LATENCY_VARIANTS)).split(",") if v.strip()]
    for v in names:
        if v not in LATENCY_VARIANTS:
            raise SystemExit(f"FDI_BENCH_LATENCY_VARIANTS: unknown variant {v!r} "
                             f"(known: {', '.join(LATENCY_VARIANTS)})")
    out = {"name": "pipeline_latency", "rounds": rounds, "variants": {}}
    pooled = {}        # variant: every sample's latency of every round (measurement -> received)
    with tempfile.TemporaryDirectory(prefix="fdi_bench_") as tmp:
        bag = "set4"
        if not quick:
            bag = str(Path(tmp) / "cont")
            continuous_bag(bag, 20.0)
        for rnd in range(rounds):
            for v in names:
                prio, extra, *kind = LATENCY_VARIANTS[v]
                sched = ["-p", f"sched_priority:={prio}"] if prio else []
                pl = _Pipeline(tmp, node_args=sched + extra, composed=kind == ["pair"])
                own = set_sched(prio) if prio else None      # the listener's threads
                try:
                    load = loadavg()
                    stamps, seen = pl.replay(1.0, bag=bag, wait_n=2, replay_args=sched)
                    lis = pl.listener
                    with lis.lock:
                        meas = dict(lis.stamps["actuator/joint_states"])
                        est = dict(lis.stamps.get("fdi/estimate", {}))
                        cmd = dict(lis.stamps["actuator/speed_command"])
                    st = _latency_stats(stamps, seen, meas, est, cmd)
                    pooled.setdefault(v, []).extend(st.pop("_latencies_ms", []))
                    st["loadavg"] = load
                    st["loadavg_end"] = loadavg()
                    # the filter's own share: the estimator's compute time per step (its status)
                    ev = pl.estimator_status()
                    st["estimator_compute_ms_mean"] = float(ev.get("compute_ms_mean", "nan"))
                    st["estimator_compute_ms_max"] = float(ev.get("compute_ms_max", "nan"))
                    st["estimator_scheduling"] = ev.get("scheduling", "?")
                    st["listener_scheduling"] = own or "normal scheduler"
                    out["variants"].setdefault(v, []).append(st)
                finally:
                    if prio:
                        set_sched(0)
                    pl.close()
    # per variant: the median over rounds of each statistic
    for v, runs in out["variants"].items():
        ok = [r for r in runs if r.get("samples")]
        summ = {}
        for k in ("latency_ms_median", "latency_ms_p90", "latency_ms_p99", "latency_ms_max",
                  "to_publication_ms_median", "to_publication_ms_p99"):
            if ok:
                summ[k] = statistics.median(r[k] for r in ok)
        summ["p99_le_2ms_rounds"] = sum(1 for r in ok if r["latency_ms_p99"] <= 2.0)
        summ["rounds_with_samples"] = len(ok)
        lat = sorted(pooled.get(v, []))
        if lat:        # all rounds' samples together: the p99 a user of this set-up sees
            summ.update({"pooled_samples": len(lat), "pooled_latency_ms_median": statistics.median(lat),
                         "pooled_latency_ms_p99": _pct(lat, 0.99), "pooled_latency_ms_p999": _pct(lat, 0.999),
                         "pooled_latency_ms_max": lat[-1],
                         "pooled_within_2ms_percent": 100.0 * sum(1 for x in lat if x <= 2.0) / len(lat)})
        out[v + "_summary"] = summ
    # the headline figures: the recommended low-latency set-up (the pair pinned to one CPU,
    # docs/NODES.md) when it ran, else the first variant run
    head = HEADLINE_VARIANT if HEADLINE_VARIANT in names else names[0]
    d = out.get(head + "_summary", {})
    out["headline_variant"] = head
    out.update({k: v for k, v in d.items() if k.startswith(("latency_ms", "pooled_latency_ms"))})
    out["samples"] = sum(r.get("samples", 0) for runs in out["variants"].values() for r in runs)
    return out


def print_result(r: dict) -> None:
    n = r["name"]
    if r.get("implemented") is False:
        print(f"{n:<16} not implemented")
    elif n == "pipeline_multi":
        for p in r["pairs_detail"]:
            print(f"{n:<16} /{p['ns']}: diagnosed {p['diagnosed']} of {p['published']} published "
                  f"(estimator's own counters: received {p['estimator_received']}, processed "
                  f"{p['estimator_processed']}, pending {p['estimator_pending']}); latency measurement "
                  f"published -> /diagnostics published median {p['latency_ms_median']:.2f} ms, p99 "
                  f"{p['latency_ms_p99']:.2f}, max {p['latency_ms_max']:.1f}; first/last tenth "
                  f"{p['lag_ms_first_tenth']:.2f}/{p['lag_ms_last_tenth']:.2f} ms; CPU "
                  + (f"pair process {p['estimator_cpu_percent']:.1f} % replay {p['replay_cpu_percent']:.1f} % "
                     f"of a core over the wall time, pair {p['estimator_cpu_ms_per_sample']:.2f} ms per sample"
                     if r.get("composed") else
                     f"estimator {p['estimator_cpu_percent']:.1f} % detector {p['detector_cpu_percent']:.1f} % "
                     f"replay {p['replay_cpu_percent']:.1f} % of a core over the wall time, estimator "
                     f"{p['estimator_cpu_ms_per_sample']:.2f} ms detector {p['detector_cpu_ms_per_sample']:.2f} ms "
                     f"per sample") + f"{' FALLS BEHIND' if p['falls_behind'] else ''}")
            if p["estimator_processed"] < p["estimator_received"]:
                ev = p.get("estimator_status", {})
                print(f"{n:<16} /{p['ns']}: estimator's last problem: {ev.get('last_problem', '?')!r}; "
                      + ", ".join(f"{k} {ev[k]}" for k in ("rejected", "out_of_order", "duplicates",
                                                           "commands_held", "no_command", "future_stamps",
                                                           "gaps", "missing_samples", "time_jump_resets", "guard_trips")
                                   if ev.get(k, "0") != "0"))
        print(f"{n:<16} {r['pairs']} pairs at 100 Hz for {r['bag_seconds']:g} s"
              f"{' as composed pair processes' if r.get('composed') else ''}"
              f"{' (SCHED_FIFO %d)' % r['sched_priority'] if r.get('sched_priority') else ''}: nodes use "
              f"{r['nodes_cpu_percent_total']:.0f} % of one core in total "
              + (f"(median per pair process {r['estimator_cpu_percent_median']:.1f} %, per sample "
                 f"{r['estimator_cpu_ms_per_sample_median']:.2f} ms), " if r.get("composed") else
                 f"(median estimator {r['estimator_cpu_percent_median']:.1f} %, detector "
                 f"{r['detector_cpu_percent_median']:.1f} %; per sample "
                 f"{r['estimator_cpu_ms_per_sample_median']:.2f} / "
                 f"{r['detector_cpu_ms_per_sample_median']:.2f} ms), ") +
              f"the ten replays {r['replays_cpu_percent_total']:.0f} %, the listener "
              f"{r['listener_cpu_percent']:.0f} %; machine busy {r['machine_busy_percent_of_all_cores']:.0f} % "
              f"of {r['cores']} cores (all users); load {r['loadavg_start']} -> {r['loadavg_end']}; "
              f"last diagnoses in {r['listener_drain_s']:.1f} s after the replays' end; "
              f"{'some pair falls behind' if r['any_falls_behind'] else 'no pair falls behind'}")
    elif n == "pipeline_memory":
        print(f"{n:<16} {r['bag_seconds_processed']:.0f} of {r['bag_seconds_target']:.0f} s bag time "
              f"({r['samples_diagnosed']}/{r['samples_target']} samples) at {r['rate_x']:g}x in "
              f"{r['wall_s']:.0f} s; load {r['loadavg_start']} -> {r['loadavg_end']}; QoS depth "
              f"{r.get('qos_depth')}, replay max_unacked {r.get('replay_max_unacked')}, paced on "
              f"{r.get('replay_pace_topic') or '-'}")
        print(f"{n:<16} replay flow control: {r.get('replay_acks') or '-'}; estimator counters "
              f"{r.get('estimator_counts')}")
        for k, v in r["nodes"].items():
            print(f"{n:<16} {k:<9} RSS start {v['rss_mb_start']:.1f} MB, after loop 1 "
                  f"{v['rss_mb_after_first_loop']:.1f}, quarter {v['rss_mb_quarter']:.1f}, end "
                  f"{v['rss_mb_end']:.1f} (max {v['rss_mb_max']:.1f}): growth {v['growth_mb']:+.1f} MB "
                  f"from start, {v['growth_mb_after_first_loop']:+.1f} after loop 1, "
                  f"{v['growth_mb_after_quarter']:+.1f} after the first quarter")
    elif n == "pipeline_rate":
        for row in r["rows"]:
            print(f"{n:<16} {row['measurements_per_s']:>7,.0f} measurements/s: diagnosed "
                  f"{row['diagnosed']}/{row['published']}")
        print(f"{n:<16} highest lossless rate {r['max_lossless_measurements_per_s']:,.0f} measurements/s")
    elif n == "pipeline_latency" and "variants" in r:
        for v, runs in r["variants"].items():
            for i, x in enumerate(runs):
                if not x.get("samples"):
                    print(f"{n:<16} {v:<8} round {i + 1}: no samples")
                    continue
                print(f"{n:<16} {v:<8} round {i + 1}: 100 Hz, measurement published -> /diagnostics "
                      f"received: median {x['latency_ms_median']:.2f} ms, p90 {x['latency_ms_p90']:.2f}, "
                      f"p99 {x['latency_ms_p99']:.2f}, max {x['latency_ms_max']:.2f} (min "
                      f"{x['latency_ms_min']:.2f}; {x['within_2ms_percent']:.1f} % <= 2 ms); -> /diagnostics "
                      f"published: median {x['to_publication_ms_median']:.2f}, p99 "
                      f"{x['to_publication_ms_p99']:.2f}, max {x['to_publication_ms_max']:.2f} ms "
                      f"({x['samples']}/{x['published']} samples; load {x['loadavg']} -> {x['loadavg_end']})")
                print(f"{n:<16} {v:<8} round {i + 1}: hops (median/p99 ms): command of the stamp published "
                      f"{x.get('command_after_ms_median', float('nan')):.3f}/{x.get('command_after_ms_p99', float('nan')):.3f} "
                      f"after the measurement, DDS to a subscriber "
                      f"{x.get('dds_hop_ms_median', float('nan')):.3f}/{x.get('dds_hop_ms_p99', float('nan')):.3f}, "
                      f"measurement -> estimate published {x.get('estimator_hop_ms_median', float('nan')):.3f}/"
                      f"{x.get('estimator_hop_ms_p99', float('nan')):.3f}, estimate -> /diagnostics published "
                      f"{x.get('detector_hop_ms_median', float('nan')):.3f}/"
                      f"{x.get('detector_hop_ms_p99', float('nan')):.3f}; EKF step in the estimator mean "
                      f"{x['estimator_compute_ms_mean']:.3f} ms, max {x['estimator_compute_ms_max']:.3f}; "
                      f"scheduling: nodes {x['estimator_scheduling']}, listener {x['listener_scheduling']}")
        for v in r["variants"]:
            sm = r.get(v + "_summary", {})
            if "latency_ms_p99" in sm:
                print(f"{n:<16} {v:<8} median of {sm['rounds_with_samples']} rounds: median "
                      f"{sm['latency_ms_median']:.2f} ms, p99 {sm['latency_ms_p99']:.2f} ms, max "
                      f"{sm['latency_ms_max']:.2f} ms; p99 <= 2 ms in {sm['p99_le_2ms_rounds']}/"
                      f"{sm['rounds_with_samples']} rounds")
            if "pooled_latency_ms_p99" in sm:
                print(f"{n:<16} {v:<8} all {sm['pooled_samples']} samples of the rounds together: median "
                      f"{sm['pooled_latency_ms_median']:.2f} ms, p99 {sm['pooled_latency_ms_p99']:.2f} ms, "
                      f"p99.9 {sm['pooled_latency_ms_p999']:.2f} ms, max {sm['pooled_latency_ms_max']:.2f} ms; "
                      f"{sm['pooled_within_2ms_percent']:.2f} % <= 2 ms")
        if r.get("headline_variant"):
            print(f"{n:<16} headline figures (JSON latency_ms_*): {r['headline_variant']}")
    else:
        print(f"{n:<16} no samples")
