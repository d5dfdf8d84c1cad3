"""ROS pipeline benchmarks for ``fdi bench``: replay → estimator → detector as three processes.

``pipeline_rate``: the whole bag set4 (300 measurements) replayed at increasing rates; per
rate the number of measurements diagnosed on ``/diagnostics`` (distinct stamps of the
detector's statuses) against the number published; the highest rate without loss is
reported. ``pipeline_latency``: at 1× (100 Hz), per measurement, the time from its arrival
at an in-process listener subscribed to ``actuator/joint_states`` (a proxy for its
publication: the same DDS hop the estimator sees) to the arrival of the detector's
``/diagnostics`` for that stamp, median and p99. Uses the launch-free harness, a domain id of
its own and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the estimator runs the compiled
backend (``backend:=numba``).

``pipeline_multi``: ten actuators, i.e. ten estimator+detector pairs in namespaces
``/act0`` … ``/act9`` (20 processes), each fed at 1× (100 Hz) by its own replay of a bag
of continuous stamps (the shipped sets concatenated); per node the CPU it used during the
replay (utime + stime from ``/proc/<pid>/stat`` over the wall time), the machine's total
CPU (``/proc/stat``, other users included) and per pair whether it falls behind: samples
the estimator's own counters (received, processed; its latest status after the listener
has drained) against the published samples, the detector's diagnostics seen by the
benchmark's listener, and the lag of each ``/diagnostics`` arrival behind the
measurement's schedule (arrival − first arrival − (stamp − first stamp)) as that listener
sees it (one Python process receiving 1,000 messages/s: on a saturated machine it is itself
the slowest consumer, hence the estimators' counters). ``pipeline_memory``: one pair, the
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
RSS for good. The listeners keep only (arrival, stamp, name) per message, not the messages.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path


def _env():
    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 80)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


class _Pipeline:
    def __init__(self, tmp: str, backend: str = "numba"):
        from ..paramfile import config_path, load_params
        from .harness import Listener, NodeProcess, write_params_file

        _env()
        est = dict(load_params(config_path("ekf_nl"), "estimator"), backend=backend,
                   diagnostics_period=1.0)
        det = load_params(config_path("detector_ekf_nl"), "detector")
        self.pfile = write_params_file(Path(tmp) / "params.yaml", {"estimator": est, "detector": det})
        self.tmp = tmp
        self.listener = Listener(name="fdi_bench")
        self.arrivals = {}
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from ._common import stamp_ns
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

        def on_meas(m):
            self.arrivals.setdefault(stamp_ns(m.header.stamp), time.monotonic())
        self.meas_sub = self.listener.node.create_subscription(JointState, "actuator/joint_states", on_meas, qos)
        # also on the command topic, so that the replay can wait for listener + estimator on both
        self.cmd_sub = self.listener.node.create_subscription(JointState, "actuator/speed_command",
                                                              lambda m: None, qos)
        self.procs = [NodeProcess("estimator", ["--params-file", str(self.pfile)], log_dir=tmp),
                      NodeProcess("detector", ["--params-file", str(self.pfile)], log_dir=tmp)]
        from .harness import status_values

        def ready():
            if any(p.poll() is not None for p in self.procs):
                raise RuntimeError("a node exited: " + " | ".join(p.output()[-500:] for p in self.procs))
            if self.listener.diag_sub.get_publisher_count() < 2:
                return False
            return any(int(status_values(s).get("estimate_subscribers", "0")) >= 1
                       for _, _, s in self.listener.statuses("estimator: filter"))
        self.listener.wait_for(ready, 60, "estimator and detector to start")

    def replay(self, rate: float, bag: str = "set4", timeout: float = 60.0, wait_n: int = 1):
        """Replay the bag once at ``rate``; returns (published stamps, {stamp: diag arrival})."""
        from ..bagio.actuator_bag import read_actuator_bag
        from ..paramfile import bag_path
        from .harness import NodeProcess

        path = Path(bag) if Path(str(bag)).exists() else bag_path(bag)
        data = read_actuator_bag(path)
        stamps = [int(s) for s in data.t0_ns + (data.t * 1e9).round().astype("int64")]
        mark = len(self.listener.diagnostics)
        self.arrivals.clear()
        rp = NodeProcess("replay", ["-p", f"bag:={path}", "-p", f"rate:={float(rate)}",
                                    "-p", f"wait_for_subscribers:={int(wait_n)}", "-p", "progress_period:=0.0"],
                         log_dir=self.tmp)
        try:
            rp.wait(timeout + len(stamps) / (100.0 * rate))
        finally:
            rp.stop()
        last = stamps[-1]
        seen = {}

        def have_last():
            for arr, st, s in self.listener.statuses("detector: ", since=mark):
                seen.setdefault(st, arr)
            return last in seen
        try:
            self.listener.wait_for(have_last, 5.0, "the last sample's diagnostics")
        except TimeoutError:
            pass
        time.sleep(0.5)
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

    from ..bagio.actuator_bag import (JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore,
                                      joint_state, read_actuator_bag)
    from ..paramfile import bag_path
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


class _CompactListener:
    """/diagnostics → [(arrival, stamp_ns, node prefix)] only; estimator statuses kept as
    the latest values per prefix (for the readiness check)."""

    def __init__(self, name="fdi_bench_compact"):
        import threading

        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from ._common import stamp_ns
        from .harness import Listener, status_values
        # the harness listener's own /diagnostics store is not used (it would keep every message)
        self.base = Listener(name=name, diagnostics_topic="/fdi_bench_unused")
        self.lock = threading.Lock()
        self.diag = []
        self.est = {}
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

        def on_diag(m):
            now = time.monotonic()
            st = m.status
            if not st:
                return
            pre = st[0].name.split(":", 1)[0]
            with self.lock:
                if pre.endswith("estimator"):
                    self.est[pre] = status_values(st[0])
                else:
                    self.diag.append((now, stamp_ns(m.header.stamp), pre))
        self.sub = self.base.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos)

    def wait_for(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred():
                    return True
            time.sleep(0.05)
        raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")

    def publishers(self) -> int:
        return self.sub.get_publisher_count()

    def close(self):
        self.base.close()


def _node_params(tmp, qos_depth=None):
    from ..paramfile import config_path, load_params
    from .harness import write_params_file
    est = dict(load_params(config_path("ekf_nl"), "estimator"), backend="numba", diagnostics_period=1.0)
    det = load_params(config_path("detector_ekf_nl"), "detector")
    if qos_depth:
        est["qos_depth"] = det["qos_depth"] = int(qos_depth)
    return write_params_file(Path(tmp) / "params.yaml", {"estimator": est, "detector": det})


def run_multi(tmp: str, quick: bool, pairs: int = 10) -> dict:
    """Ten namespaced estimator+detector pairs at 100 Hz each (see the module docstring)."""
    from .harness import NodeProcess
    _env()
    seconds = 3.0 if quick else 30.0
    bag = Path(tmp) / "cont"
    n = continuous_bag(bag, seconds)
    pfile = _node_params(tmp)
    lis = _CompactListener()
    nss = [f"act{i}" for i in range(pairs)]
    procs = {}
    try:
        for ns in nss:
            for node in ("estimator", "detector"):
                procs[f"{ns}/{node}"] = NodeProcess(node, ["--params-file", str(pfile), "-r", f"__ns:=/{ns}"],
                                                    log_dir=tmp, name=f"{ns}_{node}")

        def ready():
            for k, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{k} exited: {p.output()[-500:]}")
            return all(int(lis.est.get(f"{ns}/estimator", {}).get("estimate_subscribers", "0")) >= 1
                       for ns in nss) and lis.publishers() >= 2 * pairs
        lis.wait_for(ready, 120, f"{pairs} estimator+detector pairs to start")
        mark = len(lis.diag)
        reps = [NodeProcess("replay", ["-p", f"bag:={bag}", "-p", "rate:=1.0", "-p", "wait_for_subscribers:=1",
                                       "-p", "progress_period:=0.0", "-r", f"__ns:=/{ns}"],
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
        cpu1 = {k: cpu_seconds(p.proc.pid) for k, p in procs.items()}
        m1, w1 = machine_cpu(), time.monotonic()
        load1 = loadavg()
        last = (n - 1) * 10_000_000

        def all_last():
            got = {pre for _, st, pre in lis.diag[mark:] if st == last}
            return all(f"{ns}/detector" in got for ns in nss)
        # let this listener drain its queue (until nothing new for 5 s, at most 120 s); the
        # estimators' statuses (every 1 s, with their own received/processed counters)
        # published after the replays' end arrive behind the detectors' diagnostics
        prev, still, t_drain = -1, 0, time.monotonic() + 120
        while time.monotonic() < t_drain and still < 5:
            time.sleep(1.0)
            with lis.lock:
                cur = len(lis.diag)
            still = still + 1 if cur == prev else 0
            prev = cur
        drain_s = time.monotonic() - w1
        with lis.lock:
            rows = list(lis.diag[mark:])
            est_end = {ns: dict(lis.est.get(f"{ns}/estimator", {})) for ns in nss}
    finally:
        for p in procs.values():
            p.stop()
        lis.close()
    wall = w1 - w0
    per_pair = []
    published = {k * 10_000_000 for k in range(n)}   # (STALE statuses carry other stamps)
    for ns in nss:
        mine = sorted((st, arr) for arr, st, pre in rows if pre == f"{ns}/detector" and st in published)
        stamps = {st for st, _ in mine}
        if mine:
            s0, a0 = min(mine)
            lag = [(arr - a0) - (st - s0) / 1e9 for st, arr in mine]
            q = len(lag) // 10 or 1
            lag_first, lag_last = statistics.median(lag[:q]), statistics.median(lag[-q:])
            lag_max = max(lag)
        else:
            lag_first = lag_last = lag_max = float("nan")
        est_cpu = (cpu1[f"{ns}/estimator"] - cpu0[f"{ns}/estimator"]) / wall
        det_cpu = (cpu1[f"{ns}/detector"] - cpu0[f"{ns}/detector"]) / wall
        ev = est_end[ns]
        e_proc = int(ev.get("processed", "0"))
        e_meas = int(ev.get("measurements", "0"))
        e_pend = int(ev.get("pending", "0"))
        # behind: the estimator's latest own count is short of the replayed samples, or the
        # detector's diagnostics never arrived for every sample
        behind = e_proc < n - 100 or len(stamps) < n
        per_pair.append({"ns": ns, "published": n, "diagnosed": len(stamps),
                         "estimator_received": e_meas, "estimator_processed": e_proc,
                         "estimator_pending": e_pend,
                         "replay_cpu_percent": 100 * (rep_cpu[ns]) / wall,
                         "estimator_cpu_percent": 100 * est_cpu, "detector_cpu_percent": 100 * det_cpu,
                         "lag_ms_first_tenth": 1e3 * lag_first, "lag_ms_last_tenth": 1e3 * lag_last,
                         "lag_ms_max": 1e3 * lag_max, "falls_behind": bool(behind)})
    busy = (m1[0] - m0[0]) / max(m1[1] - m0[1], 1)
    return {"name": "pipeline_multi", "pairs": pairs, "bag_seconds": seconds, "rate_hz": 100.0,
            "wall_s": wall, "listener_drain_s": drain_s, "pairs_detail": per_pair,
            "nodes_cpu_percent_total": sum(r["estimator_cpu_percent"] + r["detector_cpu_percent"] for r in per_pair),
            "replays_cpu_percent_total": sum(r["replay_cpu_percent"] for r in per_pair),
            "estimator_cpu_percent_median": statistics.median(r["estimator_cpu_percent"] for r in per_pair),
            "detector_cpu_percent_median": statistics.median(r["detector_cpu_percent"] for r in per_pair),
            "machine_busy_percent_of_all_cores": 100 * busy, "cores": os.cpu_count(),
            "loadavg_start": load0, "loadavg_end": load1,
            "any_falls_behind": any(r["falls_behind"] for r in per_pair)}


def run_memory(tmp: str, quick: bool) -> dict:
    """RSS of replay, estimator and detector over one hour of bag time (see the docstring)."""
    from .harness import NodeProcess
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
    lis = _CompactListener()
    procs = {k: NodeProcess(k, ["--params-file", str(pfile)], log_dir=tmp, name=k)
             for k in ("estimator", "detector")}
    samples = []
    try:
        def ready():
            for k, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{k} exited: {p.output()[-500:]}")
            return int(lis.est.get("estimator", {}).get("estimate_subscribers", "0")) >= 1 and lis.publishers() >= 2
        lis.wait_for(ready, 60, "estimator and detector to start")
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
            done += sum(1 for _, st, _ in new if st < seg_ns)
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
    if name == "pipeline_latency":
        return run_latency(quick)
    with tempfile.TemporaryDirectory(prefix="fdi_bench_") as tmp:
        if name == "pipeline_multi":
            return run_multi(tmp, quick)
        if name == "pipeline_memory":
            return run_memory(tmp, quick)
        pl = _Pipeline(tmp)
        try:
            rates = [10.0] if quick else [10.0, 20.0, 40.0, 80.0, 160.0]
            rows = []
            for r in rates:
                stamps, seen = pl.replay(r)
                got = sum(1 for s in stamps if s in seen)
                rows.append({"rate_x": r, "measurements_per_s": 100.0 * r,
                             "published": len(stamps), "diagnosed": got})
            ok = [row["measurements_per_s"] for row in rows if row["diagnosed"] == row["published"]]
            return {"name": name, "rows": rows, "max_lossless_measurements_per_s": max(ok) if ok else 0.0}
        finally:
            pl.close()


def _latency_stats(stamps, seen, arrivals) -> dict:
    lat = sorted((seen[s] - arrivals[s]) * 1e3 for s in stamps if s in seen and s in arrivals)
    if not lat:
        return {"samples": 0, "published": len(stamps)}

    def pct(q):
        return lat[min(len(lat) - 1, int(round(q * (len(lat) - 1))))]
    return {"samples": len(lat), "published": len(stamps), "latency_ms_median": statistics.median(lat),
            "latency_ms_p90": pct(0.90), "latency_ms_p99": pct(0.99), "latency_ms_max": lat[-1],
            "latency_ms_min": lat[0]}


def run_latency(quick: bool) -> dict:
    """Latency at 1x (100 Hz) over a continuous bag (20 s, 2,000 measurements; quick: set4),
    ``rounds`` times, each in a fresh pipeline; the replay waits for the listener and the
    estimator (2 subscribers) so no early sample is lost. (rclpy's experimental
    EventsExecutor was tried in place of the SingleThreadedExecutor: the nodes did not come
    up within 60 s and used a full core each, so it is not offered.)"""
    rounds = 1 if quick else 2
    out = {"name": "pipeline_latency", "rounds": rounds, "executors": {}}
    with tempfile.TemporaryDirectory(prefix="fdi_bench_") as tmp:
        bag = "set4"
        if not quick:
            bag = str(Path(tmp) / "cont")
            continuous_bag(bag, 20.0)
        for rnd in range(rounds):
            for ex in ("single",):
                pl = _Pipeline(tmp)
                try:
                    load = loadavg()
                    stamps, seen = pl.replay(1.0, bag=bag, wait_n=2)
                    st = _latency_stats(stamps, seen, pl.arrivals)
                    st["loadavg"] = load
                    # the filter's own share: the estimator's compute time per step (its status)
                    from .harness import status_values
                    es = pl.listener.statuses("estimator: filter")
                    if es:
                        v = status_values(es[-1][2])
                        st["estimator_compute_ms_mean"] = float(v.get("compute_ms_mean", "nan"))
                        st["estimator_compute_ms_max"] = float(v.get("compute_ms_max", "nan"))
                    out["executors"].setdefault(ex, []).append(st)
                finally:
                    pl.close()
    # headline: the default executor's figures (median over rounds of each statistic)
    for ex, runs in out["executors"].items():
        ok = [r for r in runs if r.get("samples")]
        for k in ("latency_ms_median", "latency_ms_p90", "latency_ms_p99", "latency_ms_max"):
            if ok:
                out.setdefault(ex + "_summary", {})[k] = statistics.median(r[k] for r in ok)
    d = out.get("single_summary", {})
    out.update({k: v for k, v in d.items()})
    out["samples"] = sum(r.get("samples", 0) for r in out["executors"].get("single", []))
    return out


def print_result(r: dict) -> None:
    n = r["name"]
    if r.get("implemented") is False:
        print(f"{n:<16} not implemented")
    elif n == "pipeline_multi":
        for p in r["pairs_detail"]:
            print(f"{n:<16} /{p['ns']}: estimator received/processed {p['estimator_received']}/"
                  f"{p['estimator_processed']} of {p['published']} (its latest status), detector "
                  f"diagnosed {p['diagnosed']}; CPU estimator {p['estimator_cpu_percent']:.1f} % detector "
                  f"{p['detector_cpu_percent']:.1f} % replay {p['replay_cpu_percent']:.1f} % of a core; "
                  f"listener-seen lag first/last tenth {p['lag_ms_first_tenth']:.1f}/"
                  f"{p['lag_ms_last_tenth']:.1f} ms (max {p['lag_ms_max']:.1f})"
                  f"{' FALLS BEHIND' if p['falls_behind'] else ''}")
        print(f"{n:<16} {r['pairs']} pairs at 100 Hz for {r['bag_seconds']:g} s: nodes use "
              f"{r['nodes_cpu_percent_total']:.0f} % of one core in total (median estimator "
              f"{r['estimator_cpu_percent_median']:.1f} %, detector {r['detector_cpu_percent_median']:.1f} %), "
              f"the ten replays {r['replays_cpu_percent_total']:.0f} %; "
              f"machine busy {r['machine_busy_percent_of_all_cores']:.0f} % of {r['cores']} cores (all users); "
              f"load {r['loadavg_start']} -> {r['loadavg_end']}; listener drained {r['listener_drain_s']:.0f} s "
              f"after the end; {'some pair falls behind' if r['any_falls_behind'] else 'no pair falls behind'}")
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
    elif n == "pipeline_latency" and "executors" in r:
        for ex, runs in r["executors"].items():
            for i, x in enumerate(runs):
                if not x.get("samples"):
                    print(f"{n:<16} executor {ex:<6} round {i + 1}: no samples")
                    continue
                print(f"{n:<16} executor {ex:<6} round {i + 1}: 100 Hz latency measurement -> /diagnostics "
                      f"median {x['latency_ms_median']:.2f} ms, p90 {x['latency_ms_p90']:.2f}, "
                      f"p99 {x['latency_ms_p99']:.2f}, max {x['latency_ms_max']:.2f} ms "
                      f"({x['samples']}/{x['published']} samples; load {x['loadavg']}); EKF step in the "
                      f"estimator mean {x.get('estimator_compute_ms_mean', float('nan')):.3f} ms, max "
                      f"{x.get('estimator_compute_ms_max', float('nan')):.3f} ms")
    else:
        print(f"{n:<16} no samples")
