"""ROS pipeline benchmarks for ``fdi bench``: replay → estimator → detector as three processes.

``pipeline_rate``: the whole bag set4 (300 measurements) replayed at increasing rates; per
rate the number of measurements diagnosed on ``/diagnostics`` (distinct stamps of the
detector's statuses) against the number published; the highest rate without loss is
reported. ``pipeline_latency``: at 1× (100 Hz), per measurement, the time from its arrival
at an in-process listener subscribed to ``actuator/joint_states`` (a proxy for its
publication: the same DDS hop the estimator sees) to the arrival of the detector's
``/diagnostics`` for that stamp, median and p99. Uses the launch-free harness, a domain id of
its own and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the estimator runs the compiled
backend (``backend:=numba``). ``pipeline_multi`` and ``pipeline_memory`` are not
implemented yet and report so.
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

    def replay(self, rate: float, bag: str = "set4", timeout: float = 60.0):
        """Replay the bag once at ``rate``; returns (published stamps, {stamp: diag arrival})."""
        from ..bagio.actuator_bag import read_actuator_bag
        from ..paramfile import bag_path
        from .harness import NodeProcess

        path = bag_path(bag)
        data = read_actuator_bag(path)
        stamps = [int(s) for s in data.t0_ns + (data.t * 1e9).round().astype("int64")]
        mark = len(self.listener.diagnostics)
        self.arrivals.clear()
        rp = NodeProcess("replay", ["-p", f"bag:={path}", "-p", f"rate:={float(rate)}",
                                    "-p", "wait_for_subscribers:=1", "-p", "progress_period:=0.0"],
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


def run(name: str, quick: bool) -> dict:
    if name in ("pipeline_multi", "pipeline_memory"):
        return {"name": name, "implemented": False}
    with tempfile.TemporaryDirectory(prefix="fdi_bench_") as tmp:
        pl = _Pipeline(tmp)
        try:
            if name == "pipeline_rate":
                rates = [10.0] if quick else [10.0, 20.0, 40.0, 80.0, 160.0]
                rows = []
                for r in rates:
                    stamps, seen = pl.replay(r)
                    got = sum(1 for s in stamps if s in seen)
                    rows.append({"rate_x": r, "measurements_per_s": 100.0 * r,
                                 "published": len(stamps), "diagnosed": got})
                ok = [row["measurements_per_s"] for row in rows if row["diagnosed"] == row["published"]]
                return {"name": name, "rows": rows, "max_lossless_measurements_per_s": max(ok) if ok else 0.0}
            stamps, seen = pl.replay(1.0)
            lat = sorted((seen[s] - pl.arrivals[s]) * 1e3 for s in stamps if s in seen and s in pl.arrivals)
            if not lat:
                return {"name": name, "samples": 0}
            p99 = lat[min(len(lat) - 1, int(round(0.99 * (len(lat) - 1))))]
            return {"name": name, "samples": len(lat), "published": len(stamps),
                    "latency_ms_median": statistics.median(lat), "latency_ms_p99": p99,
                    "latency_ms_max": lat[-1]}
        finally:
            pl.close()


def print_result(r: dict) -> None:
    n = r["name"]
    if r.get("implemented") is False:
        print(f"{n:<16} not implemented")
    elif n == "pipeline_rate":
        for row in r["rows"]:
            print(f"{n:<16} {row['measurements_per_s']:>7,.0f} measurements/s: diagnosed "
                  f"{row['diagnosed']}/{row['published']}")
        print(f"{n:<16} highest lossless rate {r['max_lossless_measurements_per_s']:,.0f} measurements/s")
    elif r.get("samples"):
        print(f"{n:<16} 100 Hz: latency measurement -> /diagnostics median {r['latency_ms_median']:.2f} ms, "
              f"p99 {r['latency_ms_p99']:.2f} ms, max {r['latency_ms_max']:.2f} ms ({r['samples']} samples)")
    else:
        print(f"{n:<16} no samples")
